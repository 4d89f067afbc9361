"""Fidelity guide: when is the cheap model good enough? Measured, not argued.

1. Linear against nonlinear model, as a function of the theta amplitude: the reference
   screen (Case 1) at 15.75 Hz with the exciter force scaled so that the screen rocks more,
   both models run 30 s from the linear steady state (h = 2.5e-4 s, so the time-stepping
   error, ~1e-4, is below the differences measured), compared over the last period. Not
   3 s: the nonlinear model settles about a mean offset (~20 um in x at nominal force)
   that the linear one lacks, and its start-up transient (slowest mode: 2.8 s to decay by
   e) would otherwise be measured instead of the steady difference.
2. Case 1 against Case 2 (needs the shipped DEM table): stroke, direction, theta and the
   support forces of the loaded screen (ore as mass) and of the empty screen with the
   DEM force, both linear, 30 s from the steady state.
3. The DEM table's sampling interval: the table thinned by 2, 4, 8 and 16 against the
   full table, in the Case 2 run.

    python bench/fidelity.py     -> docs/fidelity_theta.png, docs/fidelity_*.csv
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vibscreen import TABLE4_ORE, Integrator, Load, Scheme, ScreenModel, loaded_screen, reference_empty_screen
from vibscreen import orbit
from vibscreen.steady_state import periodic_steady_state

DOCS = Path(__file__).resolve().parents[1] / "docs"
H_MAX = 2.5e-4
T_END = 30.0
QUANTITIES = ("stroke_A_m", "stroke_B_m", "direction_A_deg", "theta_amp_rad", "F_A_y_pp_N", "F_B_y_pp_N",
              "F_A_y_mean_N")


def read_out(model, t, Z, nonlinear, period):
    sel = orbit.last_whole_periods(t, period)
    q, v = Z[sel, 0:3], Z[sel, 3:6]
    mo = model.support_motion(q, v, nonlinear)
    F = model.support_forces_on_foundation(q, v, nonlinear)
    sA, angA = orbit.stroke(mo["A"][0])
    sB, _ = orbit.stroke(mo["B"][0])
    return np.array([sA, sB, math.degrees(angA), orbit.theta_amplitude(q[:, 2]),
                     orbit.peak_to_peak(F["A"][:, 1]), orbit.peak_to_peak(F["B"][:, 1]),
                     F["A"][:, 1].mean()])


def run(params, nonlinear, load, static=None):
    model = ScreenModel(params)
    ss = periodic_steady_state(model, params.F, params.omega, 0.0, static)
    integ = Integrator(model, Scheme.average_acceleration(), H_MAX, nonlinear=nonlinear)
    state = integ.initial_state(0.0, ss.q(0.0), ss.v(0.0), load)
    _, (t, Z) = integ.advance(state, T_END, load, record=True)
    return read_out(model, t, Z, nonlinear, 1.0 / params.f)


def linear_vs_nonlinear():
    base = loaded_screen(reference_empty_screen(), TABLE4_ORE)
    rows = []
    for scale in (1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0):
        p = base.replace(F=scale * base.F)
        load = Load(lambda t, p=p: p.F * np.sin(p.omega * t))
        lin, nl = run(p, False, load), run(p, True, load)
        rel = np.abs(nl - lin) / np.abs(lin)
        rows.append((scale, nl[3], rel[0], rel[1], abs(nl[2] - lin[2]), rel[3], rel[4]))
    path = DOCS / "fidelity_linear_nonlinear.csv"
    _write_csv(path, "force_scale,theta_amp_rad,stroke_A_rel_diff,stroke_B_rel_diff,direction_A_abs_diff_deg,"
                     "theta_amp_rel_diff,F_A_y_pp_rel_diff", rows)
    print("linear against nonlinear, nominal speed, exciter force scaled:")
    print(f"{'F scale':>8s} {'theta amp rad':>14s} {'stroke A':>10s} {'stroke B':>10s} {'dir A deg':>10s} "
          f"{'theta':>10s} {'F_A,y pp':>10s}")
    for r in rows:
        print(f"{r[0]:8g} {r[1]:14.3e} {r[2]:10.2e} {r[3]:10.2e} {r[4]:10.2e} {r[5]:10.2e} {r[6]:10.2e}")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    arr = np.array(rows)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for col, label in ((2, "stroke A"), (3, "stroke B"), (5, "theta amplitude"), (6, "vertical force A, p-p")):
        ax.loglog(arr[:, 1], arr[:, col], "o-", label=label)
    ax.axhline(0.01, color="gray", ls=":", lw=1)
    ax.set_xlabel("theta amplitude (rad)")
    ax.set_ylabel("|nonlinear - linear| / linear")
    ax.set_title("Linear model error against rotation amplitude (Case 1, 15.75 Hz)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(DOCS / "fidelity_theta.png", dpi=120)
    plt.close(fig)


def _write_csv(path, header, rows):
    DOCS.mkdir(exist_ok=True)
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w") as fh:
        fh.write(f"# bench/fidelity.py: linear/nonlinear Newmark average acceleration, h_max = {H_MAX:g} s, "
                 f"{T_END:g} s from the steady state, last period\n{header}\n")
        for r in rows:
            fh.write(",".join(f"{x:.6g}" if isinstance(x, float) else str(x) for x in r) + "\n")
    tmp.replace(path)


class _ThinnedTable:
    """The table's force sampled every k-th sample and interpolated linearly in between."""

    def __init__(self, table, k):
        n = table._n
        idx = np.arange(0, n, k)
        self.t = table._offset + idx * table._h
        self.period = table.period_total_s
        self.fx = np.array(table._fx)[idx]
        self.fy = np.array(table._fy)[idx]
        self.m = np.array(table._m)[idx]

    def force(self, t):
        t = np.atleast_1d(t)
        return np.column_stack([np.interp(t, self.t, f, period=self.period) for f in (self.fx, self.fy, self.m)])


def case1_vs_case2():
    from work_precision import case2_table      # the same table choice as the charts
    table, table_name = case2_table()
    empty = reference_empty_screen()
    exc = lambda t: empty.F * np.sin(empty.omega * t)   # noqa: E731
    thinned = {k: _ThinnedTable(table, k) for k in (1, 2, 4, 8, 16)}
    mean = np.array(table.mean_force())
    case2 = {k: run(empty, False, Load(exc, tb.force), mean) for k, tb in thinned.items()}
    case1_table4 = run(loaded_screen(empty, TABLE4_ORE), False, Load(exc))
    rows = [("case1_table4", *case1_table4), ("case2", *case2[1])]
    rows.insert(1, ("case1_dem_ore", *run(loaded_screen(empty, table.case1_ore()), False, Load(exc))))
    for k in (2, 4, 8, 16):
        rows.append((f"case2_table_every_{k}", *case2[k]))
    _write_csv(DOCS / "fidelity_case1_case2.csv", "run," + ",".join(QUANTITIES), rows)
    print(f"\nCase 1 against Case 2 (table {table_name}, sample interval {table.sample_interval_s * 1e3:.3f} ms):")
    print(f"{'run':24s} " + " ".join(f"{q:>14s}" for q in QUANTITIES))
    for r in rows:
        print(f"{r[0]:24s} " + " ".join(f"{x:14.5g}" for x in r[1:]))
    ref = np.array(case2[1])
    for k in (2, 4, 8, 16):
        rel = np.abs(np.array(case2[k]) - ref) / np.abs(ref)
        print(f"table thinned x{k} (interval {k * table.sample_interval_s * 1e3:.2f} ms): "
              f"stroke A {rel[0]:.2e}, theta {rel[3]:.2e}, F_A,y p-p {rel[4]:.2e}")


def main():
    linear_vs_nonlinear()
    case1_vs_case2()


if __name__ == "__main__":
    main()
