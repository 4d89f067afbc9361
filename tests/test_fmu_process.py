"""The FMU in the life of a host process (issue 14, items 1, 9, 10): runs again and again
in one process, two builds side by side, exits that neither abort nor touch freed memory,
a C host that sets nothing up for Python, and what the loader says when it cannot start.

Each case runs in a process of its own, since what it tests is what a process does (and
the failures it guards against crash or poison the process).
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
from fmu_support import built_fmu, unzipped_fmu  # noqa: E402
from test_fmu_hosts import c_host_env, compile_c_host  # noqa: E402

VALGRIND_SUPPRESSIONS = HERE / "valgrind_ld.supp"
FMPY_CLI = "import sys; from fmpy.cli import main; sys.exit(main())"


def _python(code: str, *args, timeout=300, env=None):
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code), *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=env)


def _last_json(out):
    assert out.returncode == 0, f"exit {out.returncode}\n{out.stderr[-3000:]}"
    return json.loads(out.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------ item 1: runs again
SWEEP = """
    import json, sys
    from fmpy import simulate_fmu
    fmu, n = sys.argv[1], int(sys.argv[2])
    path0 = list(sys.path)
    runs = []
    for k in range(n):
        mode = (1, 2)[k % 2]
        try:
            r = simulate_fmu(fmu, stop_time=0.05, output_interval=1e-3,
                             start_values={"ore_mode": mode}, output=["x", "F_load_y"])
            runs.append([mode, "ok", r["x"].tolist(), r["F_load_y"].tolist()])
        except Exception as e:
            runs.append([mode, f"{type(e).__name__}: {e}", None, None])
    print(json.dumps({"runs": runs, "sys_path_added": [p for p in sys.path if p not in path0]}))
"""


def test_simulate_fmu_again_and_again_in_one_process_alternating_ore_mode():
    """simulate_fmu on the .fmu file (fmpy unpacks it afresh and deletes the folder each
    time), ore_mode 1 and 2 alternating: every run succeeds and repeats its mode's first
    run bitwise; no unpack folder stays on sys.path. (pythonfmu's plain slave module:
    every ore_mode 2 run after the first failed with ModuleNotFoundError, 3 of 6.)"""
    n = 8
    res = _last_json(_python(SWEEP, built_fmu(), n))
    failed = [(k, mode, status) for k, (mode, status, _, _) in enumerate(res["runs"])
              if status != "ok"]
    assert not failed, failed
    first = {}
    for mode, _, x, f_ore in res["runs"]:
        first.setdefault(mode, (x, f_ore))
        assert (x, f_ore) == first[mode], f"ore_mode {mode}: a later run differs from the first"
    assert max(abs(v) for v in first[2][1]) > 0.0 and max(abs(v) for v in first[1][1]) == 0.0
    assert res["sys_path_added"] == []
    print(f"{n} simulate_fmu runs in one process, ore_mode 1/2 alternating: all ok, each "
          f"bitwise equal to its mode's first; sys.path unchanged")


# ------------------------------------------------------------------ item 1: two builds
MARK = '''

# --- appended by tests/test_fmu_process.py: build mark {mark!r}
import vibscreen as _mark_lib
from pythonfmu.enums import Fmi2Status as _MarkStatus

_mark_setup = VibratingScreen.setup_experiment


def _marked_setup(self, *args, **kwargs):
    self.log(f"BUILD-MARK slave={mark!r} library={{getattr(_mark_lib, 'BUILD_MARK', None)}} "
             f"file={{_mark_lib.__file__}}", _MarkStatus.warning)
    return _mark_setup(self, *args, **kwargs)


VibratingScreen.setup_experiment = _marked_setup
'''


def _build_marked(folder: Path, mark: str) -> Path:
    """VibratingScreen.fmu built from a copy of fmu_src whose slave and library say `mark`."""
    saved = list(sys.path)
    sys.path[:0] = [str(ROOT), str(ROOT / "fmu_src")]
    try:
        import build_fmu
        import VibratingScreen
        return _build_marked_with(build_fmu, VibratingScreen.INTERFACE, folder, mark)
    finally:
        sys.path[:] = saved     # pythonfmu's builder puts the slave's folder on sys.path


def _build_marked_with(build_fmu, interface, folder: Path, mark: str) -> Path:
    src = folder / f"src_{mark}"
    shutil.copytree(ROOT / "fmu_src", src, ignore=shutil.ignore_patterns(
        "__pycache__", "*.pyc", "*.egg-info", "native"))
    init = src / "vibscreen" / "__init__.py"
    init.write_text(init.read_text() + f"\nBUILD_MARK = {mark!r}\n")
    slave = src / "VibratingScreen.py"
    slave.write_text(slave.read_text() + MARK.format(mark=mark))

    def stage(dest):
        shutil.copytree(src / "vibscreen", dest / "vibscreen",
                        ignore=shutil.ignore_patterns("__pycache__", "dem"))
        return [dest / "vibscreen"]

    return build_fmu.build_slave(slave, interface, folder / f"dist_{mark}",
                                 stage=stage, canGetAndSetFMUstate=True,
                                 canSerializeFMUstate=True)


TWO_BUILDS = """
    import json, shutil, sys
    import vibscreen                       # the host's own library, imported first
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    from fmpy.simulation import calloc, free

    class Run:
        def __init__(self, path, name):
            self.dir = str(extract(path))
            md = read_model_description(path)
            self.vr = {v.name: v.valueReference for v in md.modelVariables}
            self.messages = []
            self.cb = fmi2CallbackFunctions()
            self.cb.logger = fmi2CallbackLoggerTYPE(
                lambda c, i, s, cat, m: self.messages.append(m.decode()))
            self.cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            self.cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.dir,
                                 modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
            self.fmu.instantiate(callbacks=self.cb, loggingOn=True)
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.setInteger([self.vr["ore_mode"]], [1])
            self.fmu.enterInitializationMode()
            self.fmu.exitInitializationMode()
            self.t = 0.0

        def mark(self):
            m = [m for m in self.messages if "BUILD-MARK" in m]
            return m[0] if m else None

        def steps(self, n):
            for _ in range(n):
                self.fmu.doStep(self.t, 1e-3)
                self.t += 1e-3
            return self.fmu.getReal([self.vr["x"]])[0]

        def close(self):
            self.fmu.terminate()
            self.fmu.freeInstance()
            shutil.rmtree(self.dir)

    a, b = sys.argv[1:3]
    out = {"host_library": vibscreen.__file__}
    first = Run(a, "a1")                     # A, then its folder deleted
    out["a1"] = [first.mark(), first.dir, first.steps(20)]
    first.close()
    second = Run(b, "b")                     # B, a newer build, after A's folder is gone
    third = Run(a, "a2")                     # A again, from a new folder, beside B
    out["b"] = [second.mark(), second.dir, second.steps(20)]
    out["a2"] = [third.mark(), third.dir, third.steps(20)]
    second.close()
    third.close()
    print(json.dumps(out))
"""


def test_two_builds_in_one_process_each_run_their_own_code(tmp_path):
    """Builds A and B of the FMU (slave and library each marked) in one process: A, its
    folder deleted, then B beside a second copy of A. Each instance runs its own build's
    slave and library, not the host's vibscreen. (pythonfmu's plain
    slave module: B ran A's code; a host's own vibscreen, imported first, was used.)"""
    fmu_a, fmu_b = _build_marked(tmp_path, "A"), _build_marked(tmp_path, "B")
    res = _last_json(_python(TWO_BUILDS, fmu_a, fmu_b,
                             env=dict(os.environ, PYTHONPATH=str(ROOT / "fmu_src"))))
    assert res["host_library"].startswith(str(ROOT / "fmu_src"))
    # A's second copy shares the code A's first loaded (same sources, same module names),
    # which works although that folder is gone: nothing is imported from it any more.
    for key, mark, loaded_from in (("a1", "A", "a1"), ("b", "B", "b"), ("a2", "A", "a1")):
        message = res[key][0]
        assert message is not None, f"{key}: no build mark logged"
        assert f"slave={mark!r} library={mark}" in message, (key, message)
        assert f"file={res[loaded_from][1]}/resources/" in message, (key, message)
    # The same build from two folders gives the same numbers.
    assert res["a1"][2] == res["a2"][2] == res["b"][2]
    print("build A, its folder deleted, then build B beside A again: "
          + "; ".join(f"{k}: {res[k][0].split(' file=')[0]}" for k in ("a1", "b", "a2")))


# ------------------------------------------------------------------ item 9: exits
def test_fmpy_command_line_exits_cleanly_every_time(tmp_path):
    """`fmpy simulate VibratingScreen.fmu --stop-time 2 --output-file out.csv`, 6 times:
    exit 0 and the whole CSV every time (pythonfmu 0.7's binary alone: exit 134, `free():
    corrupted unsorted chunks`, in 5 of 6 runs in one environment; heap-dependent)."""
    fmu = built_fmu()
    codes = []
    for k in range(6):
        csv = tmp_path / f"out{k}.csv"
        out = subprocess.run([sys.executable, "-c", FMPY_CLI, "simulate", str(fmu),
                              "--stop-time", "2", "--output-file", str(csv)],
                             capture_output=True, text=True, timeout=300)
        codes.append(out.returncode)
        assert out.returncode == 0, out.stderr[-3000:]
        assert "free()" not in out.stderr and "corrupted" not in out.stderr
        rows = csv.read_text().strip().splitlines()
        assert float(rows[-1].split(",")[0]) == 2.0 and len(rows) > 1000, (len(rows), rows[-1])
    print(f"fmpy simulate --stop-time 2, 6 runs: exit codes {codes}")


NO_FREE = """
    import sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    fmu = sys.argv[1]
    d = extract(fmu)
    md = read_model_description(fmu)
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="VibratingScreen",
                  instanceName="kept")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    for k in range(10):
        s.doStep(k * 1e-3, 1e-3)
    print("stepped; leaving with the instance alive and the library loaded")
"""


def test_python_host_that_never_frees_its_instance_exits_cleanly():
    """A script that instantiates, steps and leaves without fmi2FreeInstance or unloading
    the binary: exit 0, three times."""
    codes = [_python(NO_FREE, built_fmu()).returncode for _ in range(3)]
    assert codes == [0, 0, 0], codes
    print(f"Python host leaving with a live instance: exit codes {codes}")


def _valgrind(cmd, env=None, timeout=900):
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("valgrind is not installed")
    out = subprocess.run([valgrind, "--error-exitcode=99", f"--suppressions={VALGRIND_SUPPRESSIONS}"]
                         + cmd, capture_output=True, text=True, timeout=timeout, env=env)
    summary = re.findall(r"ERROR SUMMARY: (\d+) errors", out.stderr)
    return out, (int(summary[-1]) if summary else None)


def test_fmpy_command_line_under_valgrind_touches_no_freed_memory(tmp_path):
    """Under valgrind, `fmpy simulate ... --stop-time 0.2`: no invalid read or write (the
    ld.so false positive of valgrind_ld.supp aside). pythonfmu 0.7's binary alone: an
    invalid read of freed memory in finalizePythonInterpreter at every exit."""
    out, errors = _valgrind([sys.executable, "-c", FMPY_CLI, "simulate", str(built_fmu()),
                             "--stop-time", "0.2", "--output-file", str(tmp_path / "out.csv")])
    assert "finalizePythonInterpreter" not in out.stderr, out.stderr[-6000:]
    assert out.returncode == 0 and errors == 0, out.stderr[-6000:]
    print(f"valgrind, fmpy simulate 0.2 s: exit {out.returncode}, {errors} errors")


def test_runs_in_one_process_under_valgrind_touch_no_freed_memory():
    """Under valgrind, three simulate_fmu runs in one process (fmpy unloads the binary after
    each, so the loader's unload path runs twice and its exit path once): no invalid
    access."""
    out, errors = _valgrind([sys.executable, "-c", textwrap.dedent(SWEEP), str(built_fmu()),
                             "3"])
    assert "finalizePythonInterpreter" not in out.stderr, out.stderr[-6000:]
    assert out.returncode == 0 and errors == 0, out.stderr[-6000:]
    runs = json.loads(out.stdout.strip().splitlines()[-1])["runs"]
    assert [status for _, status, _, _ in runs] == ["ok"] * 3, runs
    print(f"valgrind, 3 simulate_fmu runs in one process: exit {out.returncode}, {errors} errors")


def test_c_host_under_valgrind_touches_no_freed_memory(tmp_path):
    """The C host, nothing set up for Python, returning from main normally, under valgrind:
    no invalid access (pythonfmu 0.7's binary alone: abort in free() at exit, 4 of 4)."""
    exe = compile_c_host(tmp_path)
    unzipdir, md = unzipped_fmu()
    out, errors = _valgrind([str(exe), unzipdir, md.coSimulation.modelIdentifier, md.guid,
                             "0.01", "0.001"], env=c_host_env())
    assert "finalizePythonInterpreter" not in out.stderr, out.stderr[-6000:]
    assert out.returncode == 0 and errors == 0, out.stderr[-6000:]
    print(f"valgrind, C host 10 steps: exit {out.returncode}, {errors} errors")


# ------------------------------------------------------------------ item 10: a C host
def _run_c_host(exe, unzipdir, md, env, stop="0.01"):
    return subprocess.run([str(exe), unzipdir, md.coSimulation.modelIdentifier, md.guid, stop,
                           "0.001"], capture_output=True, text=True, timeout=300, env=env)


def test_c_host_without_any_python_set_up_runs_and_exits_cleanly(tmp_path):
    """No LD_PRELOAD, PYTHONHOME, PYTHONPATH; main returns (no _exit): exit 0, 4 times
    (before: "Failed to load" without LD_PRELOAD; with it, abort at exit 4 of 4)."""
    exe = compile_c_host(tmp_path)
    unzipdir, md = unzipped_fmu()
    codes = [_run_c_host(exe, unzipdir, md, c_host_env()).returncode for _ in range(4)]
    assert codes == [0] * 4, codes
    print(f"C host, no Python environment, returning from main: exit codes {codes}")


def _copy_with_runtime(tmp_path, edit):
    unzipdir, md = unzipped_fmu()
    copy = tmp_path / "fmu"
    shutil.copytree(unzipdir, copy)
    runtime = copy / "resources" / "python_runtime.txt"
    runtime.write_text(edit(runtime.read_text()))
    return str(copy), md


def test_loader_says_what_it_tried_and_what_to_set_when_libpython_is_missing(tmp_path):
    """The FMU on a machine without the building Python (its libpython path and soname
    unknown there): fmi2Instantiate fails with a message naming what was tried and
    PYTHONFMU_LIBPYTHON; a wrong PYTHONFMU_LIBPYTHON is named with its value."""
    exe = compile_c_host(tmp_path)
    unzipdir, md = _copy_with_runtime(tmp_path, lambda t: re.sub(
        r"(?m)^(libpython|soname)=.*$",
        lambda m: f"{m.group(1)}=/no/such/dir/libpython9.9.so.1.0"
        if m.group(1) == "libpython" else "soname=libpython9.9.so.1.0", t))
    out = _run_c_host(exe, unzipdir, md, c_host_env())
    assert out.returncode != 0 and "fmi2Instantiate failed" in out.stderr
    assert "/no/such/dir/libpython9.9.so.1.0" in out.stderr and "libpython9.9.so.1.0:" in out.stderr
    assert "Set PYTHONFMU_LIBPYTHON" in out.stderr, out.stderr
    env = dict(c_host_env(), PYTHONFMU_LIBPYTHON="/nowhere/libpython3.so")
    wrong = _run_c_host(exe, unzipped_fmu()[0], md, env)
    assert wrong.returncode != 0
    assert "/nowhere/libpython3.so (PYTHONFMU_LIBPYTHON)" in wrong.stderr, wrong.stderr
    print("loader, no libpython: " + next(line for line in out.stderr.splitlines()
                                          if "Tried:" in line)[:400])


def test_loader_names_the_missing_module_and_sys_path(tmp_path):
    """An interpreter the loader started that cannot import a module the FMU needs:
    fmi2Instantiate fails naming the module, the exception and sys.path."""
    exe = compile_c_host(tmp_path)
    unzipdir, md = _copy_with_runtime(
        tmp_path, lambda t: t + "require=no_such_module_for_the_test\n")
    out = _run_c_host(exe, unzipdir, md, c_host_env())
    assert out.returncode != 0 and "fmi2Instantiate failed" in out.stderr
    assert "cannot import no_such_module_for_the_test (ModuleNotFoundError" in out.stderr, out.stderr
    assert "sys.path = [" in out.stderr and "Set PYTHONPATH" in out.stderr
