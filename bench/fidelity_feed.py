"""Fidelity against throughput: what the feed does to the screen, from the DEM feed family.

    python bench/fidelity_feed.py [--family production_19mm] [--points 17]
        -> docs/fidelity_feed.png, docs/fidelity_feed.csv, a table

For feeds from 0 to 160 % of the production run's, the linear model of the empty screen
with the family's Case 2 force at the feed's steady holdup (vibscreen.products
FamilyHoldup, vibscreen.dem_table DemTableFamily), settled (30 s from the steady state,
h_max 0.25 ms), read over the next whole loop of the family's longest table (medians of
the stroke outputs, means of the per-period amplitudes): stroke and direction at A, stroke at B, theta
amplitude, and the vertical support forces (peak-to-peak and mean). The same with the
production table alone scaled by the holdup (a family of one) shows what a single table
misses at other feeds; the family's own runs are marked.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))

from vibscreen import orbit                                          # noqa: E402
from vibscreen.dem_catalogue import DEFAULT_TABLE_NAME, load_family, load_replay  # noqa: E402
from vibscreen.products import FamilyHoldup                          # noqa: E402
from vibscreen.simulation import OreMode, ScreenSimulation, SimulationConfig  # noqa: E402

DOCS = ROOT / "docs"
PRODUCTION_FEED_KG_S = 12.0 * 78.231 / 3.6
SETTLE_S = 30.0
H_MAX = 2.5e-4
QUANTITIES = ("stroke_A_mm", "direction_A_deg", "stroke_B_mm", "theta_amp_rad",
              "F_A_y_pp_kN", "F_B_y_pp_kN", "F_A_y_mean_kN", "F_B_y_mean_kN")


def read_periods_of(family) -> int:
    """Periods to read: the longest member's loop. The DEM force is not periodic in one
    period (the bed fluctuates; a table loops over hundreds of periods), so one period's
    stroke scatters by a few tenths of a percent, and a mean over part of a loop carries
    that part's own mean force (the production table's last 126 of 597 periods: 1.3 % more
    than the whole loop's). Between two runs the force blends loops of different lengths;
    the longest one covers each member's loop once at least."""
    return max(r.table.n_periods for r in family.members)


def settled(family, holdup_kg: float, read_periods: int) -> list[float]:
    """Settled for SETTLE_S, then read over ``read_periods`` whole periods (medians of the
    per-step stroke outputs, means of the per-period amplitudes)."""
    sim = ScreenSimulation(SimulationConfig(ore_mode=OreMode.DEM_TABLE, dem_table=family,
                                            ore_holdup_kg=holdup_kg, h_max=H_MAX))
    period = 1.0 / sim.body.f
    H = period / 64
    n = int(math.ceil(SETTLE_S / period)) * 64
    n_read = read_periods * 64
    names = ("stroke_A", "stroke_angle_A", "stroke_B", "theta", "A.F_y", "B.F_y")
    rows = np.empty((n_read, len(names)))
    for k in range(n + n_read):
        sim.step(H)
        if k >= n:
            out = sim.outputs()
            rows[k - n] = [out[name] for name in names]
    per = lambda name: rows[:, names.index(name)].reshape(read_periods, 64)
    fa, fb, theta = per("A.F_y"), per("B.F_y"), per("theta")
    pp = lambda a: float(np.mean(a.max(axis=1) - a.min(axis=1)))
    return [float(np.median(per("stroke_A"))) * 1e3,
            math.degrees(float(np.median(per("stroke_angle_A")))),
            float(np.median(per("stroke_B"))) * 1e3,
            float(np.mean([orbit.theta_amplitude(row) for row in theta])),
            pp(fa) / 1e3, pp(fb) / 1e3, float(fa.mean()) / 1e3, float(fb.mean()) / 1e3]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--family", default=DEFAULT_TABLE_NAME)
    p.add_argument("--points", type=int, default=17)
    a = p.parse_args(argv)
    family = load_family(a.family, 12.0)
    single = load_replay(a.family, 12.0).family()
    law = FamilyHoldup(family)
    law_single = FamilyHoldup(single)
    feeds = np.linspace(0.0, 1.6 * PRODUCTION_FEED_KG_S, a.points)
    member_feeds = [q / law.simulated_share for q in family.feeds_kg_s]
    # a grid point that is a run's feed to round-off is that run's point, listed once
    near_run = np.isclose(feeds[:, None], np.array(member_feeds)[None, :], rtol=1e-9).any(axis=1)
    feeds = np.unique(np.concatenate([feeds[~near_run], member_feeds]))
    read_family, read_single = read_periods_of(family), read_periods_of(single)
    rows = []
    for f in feeds:
        m = law.steady_mass_kg(law.simulated_share * f)
        m1 = law_single.steady_mass_kg(law_single.simulated_share * f)
        fam = settled(family, m, read_family)
        one = settled(single, m1, read_single)
        is_member = bool(np.any(np.isclose(f, member_feeds, rtol=1e-12)))
        rows.append((f * 3.6, m, m1, is_member, fam, one))
        print(f"feed {f * 3.6:7.1f} t/h{' (DEM run)' if is_member else '          '}: holdup "
              f"{m:7.0f} kg (single table {m1:7.0f}); stroke A {fam[0]:.3f} mm ({one[0]:.3f}), "
              f"dir {fam[1]:.2f} deg ({one[1]:.2f}), theta {fam[3]:.3e} ({one[3]:.3e}), "
              f"F_A,y pp {fam[4]:.1f} kN ({one[4]:.1f}), mean {fam[6]:.1f} kN ({one[6]:.1f})",
              flush=True)
    DOCS.mkdir(exist_ok=True)
    with open(DOCS / "fidelity_feed.csv", "w") as fh:
        fh.write(f"# bench/fidelity_feed.py: family {a.family!r}, linear, h_max {H_MAX} s, "
                 f"{SETTLE_S} s settled, read over {read_family} periods ({read_single} for the "
                 f"single table, its loop); single = the {a.family!r} table alone\n")
        fh.write("feed_t_h,dem_run,holdup_kg,holdup_single_kg," + ",".join(QUANTITIES) + ","
                 + ",".join(q + "_single" for q in QUANTITIES) + "\n")
        for f, m, m1, mem, fam, one in rows:
            fh.write(f"{f:.3f},{int(mem)},{m:.3f},{m1:.3f}," + ",".join(f"{v:.6g}" for v in fam)
                     + "," + ",".join(f"{v:.6g}" for v in one) + "\n")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    x = np.array([r[0] for r in rows])
    mem = np.array([r[3] for r in rows])
    for ax, (k, label) in zip(axes.ravel(), ((None, "ore on the decks (t)"), (0, "stroke at A (mm)"),
                                             (1, "direction at A (deg)"), (3, "theta amplitude (rad)"),
                                             (4, "F_A,y peak-to-peak (kN)"), (6, "F_A,y mean (kN)"))):
        if k is None:
            fam_y, one_y = np.array([r[1] for r in rows]) / 1e3, np.array([r[2] for r in rows]) / 1e3
        else:
            fam_y, one_y = np.array([r[4][k] for r in rows]), np.array([r[5][k] for r in rows])
        ax.plot(x, fam_y, "-", label=f"family {a.family!r} (interpolated)")
        ax.plot(x[mem], fam_y[mem], "o", color="C0", label="its DEM runs")
        ax.plot(x, one_y, "--", color="C1", label=f"the {a.family!r} table alone, scaled")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("feed (t/h, all size classes)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("What the feed does to the screen (Case 2, linear, settled)")
    fig.tight_layout()
    fig.savefig(DOCS / "fidelity_feed.png", dpi=110)
    plt.close(fig)
    print(f"wrote {DOCS / 'fidelity_feed.png'} and {DOCS / 'fidelity_feed.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
