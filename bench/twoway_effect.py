"""What two-way coupling changes: the screen on the one-way table (the paper's Case 2: the
DEM decks moved with Table 2) against the screen on the two-way table (the DEM decks moved
with the screen's own settled Case 2 motion, iterated to a fixed point: vibscreen.dem.twoway).

    python bench/twoway_effect.py [--one-way production] [--two-way production_twoway]
        -> docs/twoway_effect.png, docs/twoway_effect.csv, a table

For each table: the linear model of the empty screen with the table's force at the table's
own holdup, settled as bench/fidelity_feed.py settles it (30 s) and read over one whole loop
of the table (its window: medians of the stroke outputs, means of the per-period
amplitudes and of the support forces; a part of the loop would carry that part's own mean
force): stroke and direction at A, stroke at B, theta amplitude, vertical support forces;
and from the table itself: the ore on the decks, its residence time and the F_y spectrum
at 0.5X ... 4X. The spectra are compared over pieces of equal length (the shorter table's
window, even, so that the half orders sit on bins), averaged over the pieces the longer
table holds, with their spread: a sub-harmonic whose phase wanders looks weaker in one bin
of a longer window, so windows of unequal length would not compare. The chart adds the
iteration's history (the two-way table's metadata, else dem_tables/twoway/history.json):
the stroke the DEM was driven with and the model's answer on each table.

Any two tables compare the same way (``--labels``, ``--out``): the 19 mm set-up against the
production one (issue 13), where the third panel shows each deck's share of the vertical
force instead:

    python bench/twoway_effect.py --one-way production --two-way production_19mm \
        --labels "production" "with 19 mm" --out table_19mm_effect
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))

from fidelity_feed import QUANTITIES, settled                        # noqa: E402
from vibscreen.dem.spectra import spectrum_multiples                # noqa: E402
from vibscreen.dem.twoway import harmonics_from_rows, response_of     # noqa: E402
from vibscreen.dem_catalogue import load_family, load_table                          # noqa: E402

DOCS = ROOT / "docs"
HISTORY = ROOT / "dem_tables" / "twoway" / "history.json"
ORDERS = (0.5, 1, 1.5, 2, 3, 4)


def spectrum_pieces(fy, n_periods: int, piece_periods: int) -> dict:
    """F_y amplitudes at ORDERS (kN, machine) over consecutive pieces of ``piece_periods``
    of a window of ``n_periods``: their mean, least and largest."""
    spp = fy.size // n_periods
    n = n_periods // piece_periods
    specs = [spectrum_multiples(fy[k * piece_periods * spp:(k + 1) * piece_periods * spp],
                                spp, ORDERS) for k in range(n)]
    out = {}
    for o in ORDERS:
        amps = np.array([sp[f"{o:g}X"] for sp in specs]) / 1e3
        out[f"Fy_{o:g}X_kN"] = float(amps.mean())
        out[f"Fy_{o:g}X_min_kN"] = float(amps.min())
        out[f"Fy_{o:g}X_max_kN"] = float(amps.max())
    out["spectrum_pieces"] = n
    return out


def table_numbers(table, piece_periods: int) -> dict:
    meta = table.metadata
    scale = float(meta["dem_scale"])
    holdup = float(meta["loop"]["mean_ore_mass_kg"])
    feed = float(meta["run"]["feed_kg_s"])
    fy = table.samples()[:, 1]
    driven = response_of(harmonics_from_rows(meta["deck_motion"]["harmonics"]),
                         float(meta["excitation"]["frequency_hz"]))
    out = dict(driven_stroke_A_mm=driven["stroke_A_m"] * 1e3,
               driven_direction_A_deg=driven["direction_A_deg"],
               driven_theta_amp_rad=driven["theta_amplitude_rad"],
               holdup_machine_kg=holdup * scale, residence_s=holdup / feed,
               weight_error=float(meta["checks"]["weight"]["relative_error"]),
               periods=table.n_periods, Fy_mean_kN=float(fy.mean()) / 1e3)
    out.update(spectrum_pieces(fy, table.n_periods, piece_periods))
    return out


def model_numbers(table) -> dict:
    family = load_family(table.source, float(table.metadata["dem_scale"]))
    row = settled(family, family.reference_holdup_kg, read_periods=table.n_periods)
    return dict(zip(QUANTITIES, row))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--one-way", default="production")
    p.add_argument("--two-way", default="production_twoway",
                   help="a table name under dem_tables/ or a path (e.g. an iteration's table)")
    p.add_argument("--labels", nargs=2, default=["one-way", "two-way"],
                   help="names of the two tables in the table and the chart")
    p.add_argument("--out", default="twoway_effect", help="docs/<out>.png and .csv")
    a = p.parse_args(argv)
    first, second = a.labels
    two_way_run = a.labels == ["one-way", "two-way"]     # the default: the two-way comparison
    tables = {first: load_table(a.one_way), second: load_table(a.two_way)}
    piece = min((t.n_periods // 2) * 2 for t in tables.values())
    rows = {}
    for label, table in tables.items():
        rows[label] = {**model_numbers(table), **table_numbers(table, piece)}
    keys = list(rows[first])
    print(f"spectra over pieces of {piece} periods (mean of the pieces, [least, largest])")
    print(f"{'quantity':22s} {first:>12s} {second:>12s} {'change':>9s}")
    for k in keys:
        x, y = rows[first][k], rows[second][k]
        if k.endswith(("_deg", "_error", "periods", "pieces")):
            change = f"{y - x:+8.3f}"
        else:
            change = f"{y / x - 1.0:+8.2%}"
        print(f"{k:22s} {x:12.5g} {y:12.5g} {change:>9s}")
    DOCS.mkdir(exist_ok=True)
    csv_path, png_path = DOCS / f"{a.out}.csv", DOCS / f"{a.out}.png"
    with open(csv_path, "w") as fh:
        fh.write(f"# bench/twoway_effect.py: {first} {a.one_way!r}, {second} {a.two_way!r}; "
                 f"model linear, settled 30 s, read over one loop of each table; spectra over pieces "
                 f"of {piece} periods (mean, min, max)\n")
        if two_way_run:
            fh.write("quantity,one_way,two_way\n")
        else:
            fh.write(f"quantity,{first},{second}\n")
        for k in keys:
            fh.write(f"{k},{rows[first][k]:.6g},{rows[second][k]:.6g}\n")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.4))
    ax = axes[0]
    w = 0.38
    xs = np.arange(len(ORDERS))
    for i, label in enumerate(rows):
        r = rows[label]
        mean = np.array([r[f"Fy_{o:g}X_kN"] for o in ORDERS])
        spread = np.array([[mean[j] - r[f"Fy_{o:g}X_min_kN"], r[f"Fy_{o:g}X_max_kN"] - mean[j]]
                           for j, o in enumerate(ORDERS)]).T
        ax.bar(xs + (i - 0.5) * w, mean, w, yerr=spread, capsize=2,
               label=f"{label} ({r['spectrum_pieces']} piece{'s' if r['spectrum_pieces'] > 1 else ''})")
    ax.set_xticks(xs, [f"{o:g}X" for o in ORDERS])
    ax.set_yscale("log")
    ax.set_ylabel("ore F_y amplitude, machine (kN)")
    ax.set_title(f"force spectrum, pieces of {piece} periods")
    ax.legend(fontsize=8)
    ax = axes[1]
    names = ["stroke_A_mm", "stroke_B_mm", "theta_amp_rad", "F_A_y_pp_kN", "F_B_y_pp_kN",
             "F_A_y_mean_kN", "F_B_y_mean_kN", "Fy_1X_kN", "Fy_2X_kN", "holdup_machine_kg",
             "residence_s"]
    # ratios of magnitudes: a mean support load of -15 kN against -14 kN is 7 % more load
    change = [100.0 * (rows[second][k] / rows[first][k] - 1.0) for k in names]
    ax.barh(range(len(names)), change, color="C0")
    ax.set_yticks(range(len(names)), [n.replace("_mean_kN", " |mean|") for n in names], fontsize=8)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel(f"{second} against {first} (%)")
    ax.set_title(f"what {second} changes")
    ax.grid(True, axis="x", alpha=0.3)
    ax = axes[2]
    two_way_meta = tables[second].metadata
    hist = (two_way_meta["twoway"]["history"] if "twoway" in two_way_meta
            else json.loads(HISTORY.read_text())
            if HISTORY.exists() and two_way_run else None)
    if hist:
        k = [h["iteration"] for h in hist]
        driven = [h["driven_response"]["stroke_A_m"] * 1e3 for h in hist]
        answer = [h["model"]["response"]["stroke_A_m"] * 1e3 if "model" in h else np.nan for h in hist]
        ax.plot(k, driven, "s--", label="stroke A the DEM was driven with")
        ax.plot(k, answer, "o-", label="stroke A the model answers on its table")
        ax.set_xticks(k)
        ax.set_xlabel("iteration")
        ax.set_ylabel("stroke at A (mm)")
        ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.set_title("the fixed-point iteration")
    else:
        # each deck's share of the mean vertical force (the ore each deck carries)
        meshes = ("upper", "lower", "walls")
        for i, label in enumerate(rows):
            by_mesh = tables[label].metadata["checks"]["fy_by_mesh_mean_N"]
            total = sum(by_mesh.values())
            ax.bar(np.arange(3) + (i - 0.5) * w, [100.0 * by_mesh.get(m, 0.0) / total
                                                  for m in meshes], w, label=label)
        ax.set_xticks(range(3), [f"{m} deck" if m != "walls" else m for m in meshes])
        ax.set_ylabel("share of the mean vertical force (%)")
        ax.legend(fontsize=8)
        ax.grid(True, axis="y", alpha=0.3)
        ax.set_title("where the ore's weight goes")
    fig.suptitle("Two-way coupling at steady state against the paper's one-way Case 2"
                 if two_way_run else
                 f"The screen on two tables: {second} ({a.two_way}) against {first} ({a.one_way})")
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
    print(f"wrote {png_path} and {csv_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
