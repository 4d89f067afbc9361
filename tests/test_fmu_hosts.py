"""VibratingScreen.fmu in two importers besides fmpy: libcosim (libcosimpy) and a C host."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from fmu_support import built_fmu, simulate, unzipped_fmu  # noqa: E402

NAMES = ["x", "y", "theta", "v_x", "A.x", "A.y", "B.F_y", "stroke_A", "stroke_B",
         "stroke_angle_A"]
CASES = {
    "case1_linear": dict(ore_mode=1),
    "empty_nonlinear_from_rest": dict(ore_mode=0, nonlinear=True, start_steady=False),
}


def _rel_err(a, b):
    scale = np.maximum(np.abs(b).max(axis=0), 1e-300)
    return (np.abs(a - b) / scale).max()


def _taskset():
    return ["taskset", "-c", "0"] if shutil.which("taskset") else []


@pytest.mark.parametrize("case", sorted(CASES))
def test_libcosim_runs_the_fmu_with_fmpys_result(case):
    pytest.importorskip("libcosimpy")
    fmu = built_fmu()
    params = CASES[case]
    out = subprocess.run(
        _taskset() + [sys.executable, str(HERE / "libcosim_run.py"), str(fmu), "0.5", "1e-3",
                      json.dumps(params), json.dumps(NAMES)],
        capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    cosim = json.loads(out.stdout.strip().splitlines()[-1])
    ref = simulate(params, stop_time=0.5)
    assert np.allclose(cosim["time"], ref["time"][1:], atol=1e-12)
    a = np.column_stack([cosim[n] for n in NAMES])
    b = np.column_stack([ref[n][1:] for n in NAMES])
    # libcosim steps on an integer-nanosecond grid, fmpy on k * 1e-3: the time values
    # differ by round-off only, and so do the results.
    assert _rel_err(a, b) < 1e-12


def c_host_env():
    """A C host's environment: nothing set up for Python (the FMU's loader finds libpython
    and numpy itself). Skips where the building Python has no shared libpython."""
    libdir = sysconfig.get_config_var("LIBDIR")
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    libpython = os.path.join(libdir, soname)
    if not os.path.exists(libpython):
        pytest.skip(f"no shared libpython at {libpython} (a static Python cannot host the FMU)")
    return {k: v for k, v in os.environ.items()
            if k not in ("LD_PRELOAD", "LD_LIBRARY_PATH", "PYTHONHOME", "PYTHONPATH")
            and not k.startswith("PYTHONFMU_")}


def compile_c_host(folder: Path) -> Path:
    """tests/c_host/fmi2_host.c compiled with gcc against fmpy's FMI 2 headers."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is not installed")
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    exe = folder / "fmi2_host"
    subprocess.run([gcc, "-std=c99", "-D_GNU_SOURCE", "-Wall", "-Wextra", "-Werror", "-O1",
                    f"-I{headers}", str(HERE / "c_host" / "fmi2_host.c"), "-ldl", "-o", str(exe)],
                   check=True, capture_output=True, text=True)
    return exe


def test_c_host_runs_the_fmu(tmp_path):
    exe = compile_c_host(tmp_path)
    unzipdir, md = unzipped_fmu()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    params = dict(ore_mode=1, nonlinear=True)
    args = [str(exe), unzipdir, md.coSimulation.modelIdentifier, md.guid, "0.4", "0.001",
            f"i:{vr['ore_mode']}=1", f"b:{vr['nonlinear']}=1"] + [f"o:{vr[n]}" for n in NAMES]
    out = subprocess.run(args, env=c_host_env(), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "state-replay identical" in out.stderr
    assert "zero step rejected" in out.stderr and "step size 0.0 s is invalid" in out.stderr
    rows = np.array([[float(x) for x in line.split(",")] for line in out.stdout.split()])
    ref = simulate(params, stop_time=0.4)
    assert rows.shape == (400, 1 + len(NAMES))
    assert np.allclose(rows[:, 0], ref["time"][1:], atol=1e-12)
    b = np.column_stack([ref[n][1:] for n in NAMES])
    # The C host's times are half * h + k * h after its state round-trip, fmpy's k * h:
    # only round-off apart.
    assert _rel_err(rows[:, 1:], b) < 1e-12
