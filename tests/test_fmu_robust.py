"""Issue 14: the FMU under the hosts its users run it in: masters that keep their own clock,
state as data, large steps, absurd starts, messages that name the variable, declared
ranges, the FMI call sequence, and a fuzz walk over every parameter and input.

Most tests drive the library's Stepper or the slave class in-process (fast; the FMU
boundary is not what they test); each item has one test through the built FMU too.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "fmu_src"))

from fmu_support import Instance  # noqa: E402
from vibscreen.interface import build_stepper, parameter_defaults  # noqa: E402
from vibscreen.planner import StepRejected, Stepper  # noqa: E402
from vibscreen.simulation import OUTPUT_NAMES  # noqa: E402

REPO_TABLES = ROOT / "dem_tables"
DAY = 86400.0
ZEROS = [0.0, 0.0, 0.0, 0.0]


def stepper(t0=0.0, **params):
    values = {**parameter_defaults(), "ore_mode": 0, **params, "start_time": t0}
    return build_stepper(values, 0.0, REPO_TABLES)[0]


# ---------------------------------------------------------------------- 2: masters' clocks
def running_sum(t0, H, n):
    t = t0
    for _ in range(n):
        yield t, H
        t += H


def start_plus_k_steps(t0, H, n):
    for k in range(n):
        yield t0 + k * H, H


def nanoseconds(t0, H, n):
    """libcosim's clock: integer nanoseconds, converted at every call."""
    ns0, dns = round(t0 * 1e9), round(H * 1e9)
    for k in range(n):
        yield (ns0 + k * dns) * 1e-9, dns * 1e-9


@pytest.mark.parametrize("master,t0,H,n", [
    (running_sum, 0.0, 1e-3, 300_000),          # was refused at step 257 023
    (running_sum, 1000.0, 1e-3, 20_000),        # was refused after 2 047 steps
    (running_sum, 3 * DAY, 1e-3, 50_000),
    (start_plus_k_steps, 3 * DAY, 1e-3, 20_000),
    (nanoseconds, 3 * DAY, 1e-3, 20_000),
    (running_sum, 0.0, 0.1, 1_000_000),         # 28 hours in one run
    (running_sum, 30 * DAY, 0.05, 200_000),
], ids=["sum-0", "sum-1000s", "sum-3d", "t0+kH-3d", "ns-3d", "sum-0-1e6steps",
        "sum-30d-0.05s"])
def test_masters_clocks_are_followed_for_days(master, t0, H, n):
    """FMI's communication point is the master's time: a master that adds up its own time
    drifts from t0 + k H by ulps every step, and every step must still be taken; the FMU
    then reports the master's time (Stepper.t) and its simulation follows it to round-off."""
    st = stepper(t0, h_max=min(H, 5e-4) if H < 0.01 else H)
    end = None
    for t, h in master(t0, H, n):
        try:
            st.step(t, h, ZEROS, 0.0)
        except StepRejected as e:
            pytest.fail(f"{master.__name__} from {t0} s: step at t = {t!r} s refused: {e}")
        end = t + h
    assert st.t == end
    # A change of input ends the plan being handed out: the simulation's clock (the plan's
    # grid until then) is relabelled with the master's, which must be within the drift
    # the plan's steps were allowed.
    st.step(end, H, [1.0, 0.0, 0.0, 0.0], 0.0)
    assert st.sim.t == st.t == end + H
    assert np.all(np.isfinite(st.row))
    exact = t0 + n * H
    print(f"{master.__name__} from t0 = {t0:g} s, H = {H:g} s: {n} steps to {end:.9f} s "
          f"(the master's clock {end - exact:+.2e} s from t0 + n H)")


def test_fmu_follows_a_master_that_adds_up_its_time():
    """Through the FMU: a master that keeps t += 1 ms from t0 = 1000 s (fmu_support's
    Instance does exactly that) had its step 2 048 discarded."""
    a = Instance("clock", {"ore_mode": 1}, start_time=1000.0)
    statuses = [a.step(1e-3) for _ in range(5000)]
    refused = [k for k, s in enumerate(statuses) if s != 0]
    assert not refused, (refused[:3], [m for s, m in a.messages if s >= 2][:2])
    assert np.all(np.isfinite(a.get(list(OUTPUT_NAMES))))
    a.free()


# ---------------------------------------------------------------------- 4: memory per step
_MEMORY_SCRIPT = r'''
import json, resource, sys
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
unzipdir = sys.argv[1]
md = read_model_description(unzipdir)
vr = {v.name: v.valueReference for v in md.modelVariables}
fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName="memory")
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.setInteger([vr["ore_mode"]], [0])
fmu.enterInitializationMode()
fmu.exitInitializationMode()

def peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

def step(t, H):
    try:
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=H)
        return 0
    except FMICallException as e:
        return e.status

out = {}
out["warm-up"] = (step(0.0, 1e-3), peak_mb())
out["10 s"] = (step(1e-3, 10.0), peak_mb())
out["100 s"] = (step(10.001, 100.0), peak_mb())
# Steps of 1e2 and 1e4 s that diverge in their first chunk of substeps (an input of 1e30
# N): whatever a step allocates before its substeps run is measured without running
# 2e7 substeps. The state stays at 110.001 s.
fmu.setReal([vr["F_x_ext"]], [1e30])
out["100 s, diverging"] = (step(110.001, 100.0), peak_mb())
out["1e4 s, diverging"] = (step(110.001, 1e4), peak_mb())
print(json.dumps(out))
'''


def test_memory_per_step_is_bounded_whatever_the_step_size():
    """doStep(0, 1e4 s) peaked at 4.7 GB: the substep grid of a step was held as two lists
    of m floats (2e7 substeps at h_max = 0.5 ms). The peak RSS of one process (through the
    FMU) after steps of 10 s and 100 s, then after steps of 1e2 and 1e4 s that stop in
    their first chunk, must not grow with H."""
    from fmu_support import unzipped_fmu
    unzipdir, _ = unzipped_fmu()
    run = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, unzipdir], capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    status = {k: v[0] for k, v in out.items()}
    peak = {k: v[1] for k, v in out.items()}
    assert status == {"warm-up": 0, "10 s": 0, "100 s": 0, "100 s, diverging": 2,
                      "1e4 s, diverging": 2}, status
    grow_real = peak["100 s"] - peak["10 s"]
    grow_short = peak["1e4 s, diverging"] - peak["100 s"]
    print(f"peak RSS: {peak['warm-up']:.1f} MB after one 1 ms step; +{peak['10 s'] - peak['warm-up']:.1f}"
          f" MB for 10 s, +{grow_real:.1f} MB more for 100 s, +{grow_short:.1f} MB more for "
          f"1e4 s (diverging in its first chunk)")
    # A 100 s step's grid as lists was 13 MB (2 x 2e5 floats), a 1e4 s step's 1.3 GB; what
    # a step holds now is one chunk of 4096 substeps (~1 MB of rows) and the stroke window
    # of one period. 4 MB leaves room for the allocator's slack.
    assert grow_real < 4.0 and grow_short < 4.0
