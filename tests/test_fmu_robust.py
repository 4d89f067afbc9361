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
