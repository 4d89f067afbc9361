"""Partition curves of the decks (the paper's Figure 7 form) and their screening efficiency,
from the partition counts of the shipped DEM tables.

    python bench/partition_curves.py [TABLE ...]     -> docs/partition_curves.png, a table

For each size class a run simulated, the partition number of a deck is the share of the
class reaching that deck which leaves over its end (equation 11: overflow / feed, by
mass; a class is one size, so by count too). Upper deck: of all the class's leavers;
lower deck: of those that came through the upper deck. Efficiency, per deck and cut size
(the slot width): the share of the undersize fed to the deck that passes it (undersize
recovery) and the share of the oversize fed to it that stays on it (oversize retention);
a deck fed no class of one kind has no such efficiency (printed as -). Overall (the screen
as one separator at the lower deck's cut, the plant's sold product being what passes both
decks): a class's overall partition number is the share of its feed leaving in either
overflow, and the undersize recovery is the share of the feed finer than the lower deck's
slots that reaches the undersize.
"""
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))

from vibscreen.dem_catalogue import available_tables, load_table  # noqa: E402

DOCS = ROOT / "docs"


def deck_numbers(meta: dict) -> dict:
    """Per class: (diameter mm, fed, upper partition, reached lower, lower partition) and each
    deck's efficiencies by mass, from a table's metadata."""
    cfg = meta["run"]["config_values"]
    cut_upper = cfg["geometry"]["upper"]["slot_width_mm"]
    cut_lower = cfg["geometry"]["lower"]["slot_width_mm"]
    share = dict(zip(cfg["feed"]["diameters_mm"], cfg["feed"]["mass_percent"]))
    rows = []
    # the steady window's counts (the ledger), the ones the FMU's products come from
    for c in meta["partition"]["mass_balance"]["classes"]:
        over_u, over_l, under = c["left_over_upper"], c["left_over_lower"], c["passed_lower"]
        total = over_u + over_l + under
        reached = over_l + under
        rows.append(dict(d_mm=c["diameter_mm"], mass_share=share[c["diameter_mm"]] / 100.0,
                         upper=over_u / total if total else None,
                         lower=over_l / reached if reached else None,
                         overall=(over_u + over_l) / total if total else None,
                         reached_lower=reached / total if total else None))
    return dict(rows=rows, efficiency=dict(upper=_efficiency(rows, cut_upper, "upper"),
                                           lower=_efficiency(rows, cut_lower, "lower"),
                                           overall=_efficiency(rows, cut_lower, "overall")),
                cut_mm=dict(upper=cut_upper, lower=cut_lower, overall=cut_lower))


def _efficiency(rows, cut_mm: float, deck: str) -> dict:
    # mass fed to the deck per class: the whole class for the upper deck (and the screen
    # overall), the share that came through it for the lower one
    fed_under = fed_over = passed = kept = 0.0
    for r in rows:
        if r[deck] is None:
            continue
        fed = r["mass_share"] * (r["reached_lower"] if deck == "lower" else 1.0)
        if r["d_mm"] < cut_mm:
            fed_under += fed
            passed += fed * (1.0 - r[deck])
        else:
            fed_over += fed
            kept += fed * r[deck]
    return dict(undersize_recovery=passed / fed_under if fed_under else None,
                oversize_retention=kept / fed_over if fed_over else None)


def main(argv=None) -> int:
    names = (argv if argv is not None else sys.argv[1:]) or [
        n for n in available_tables() if load_table(n).steady]
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    decks = ("upper", "lower", "overall")
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2), sharey=True)
    print(f"{'table':24s} {'deck':6s} {'cut mm':>6s} {'undersize recovery':>19s} "
          f"{'oversize retention':>19s}  partition numbers (d mm: c)")
    for name in names:
        meta = load_table(name).metadata
        nums = deck_numbers(meta)
        for ax, deck in zip(axes, decks):
            pts = [(r["d_mm"], r[deck]) for r in nums["rows"] if r[deck] is not None]
            if pts:
                ax.plot(*zip(*sorted(pts)), "o-", label=name)
            eff = nums["efficiency"][deck]
            fmt = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
            print(f"{name:24s} {deck:6s} {nums['cut_mm'][deck]:6.0f} "
                  f"{fmt(eff['undersize_recovery']):>19s} {fmt(eff['oversize_retention']):>19s}  "
                  + ", ".join(f"{d:g}: {c:.3f}" for d, c in sorted(pts)))
    for ax, deck in zip(axes, decks):
        cut = deck_numbers(load_table(names[0]).metadata)["cut_mm"][deck]
        ax.axvline(cut, color="gray", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_xlabel("particle size (mm)")
        ax.set_title(f"{deck} deck ({cut:g} mm slots)" if deck != "overall" else
                     f"both decks: share in either overflow (cut {cut:g} mm)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("partition number (share to the deck's overflow)")
    axes[0].legend(fontsize=8)
    fig.suptitle("Partition curves of the overflow (the paper's Figure 7), DEM tables")
    fig.tight_layout()
    DOCS.mkdir(exist_ok=True)
    fig.savefig(DOCS / "partition_curves.png", dpi=110)
    plt.close(fig)
    print(f"wrote {DOCS / 'partition_curves.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
