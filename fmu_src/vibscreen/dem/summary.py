"""``python -m vibscreen.dem.summary TABLE``: a table's run, checks, Case 1 ore and partition
as Markdown (what dem_tables/README.md quotes), against Table 4 where it has a value (the reference screen's tables)."""
from __future__ import annotations

import sys

from ..dem_catalogue import load_table
from ..loading import TABLE4_ORE


def summary(name_or_path) -> str:
    t = load_table(name_or_path)
    m = t.metadata
    run, loop, chk, c1 = m["run"], m["loop"], m["checks"], m["case1_ore"]
    w, sp = chk["weight"], chk["spectrum_Fy_model_N"]
    # Table 4 is the reference screen's ore: another screen's table is not compared with it
    on_reference = m.get("screen", {}).get("name", "reference") == "reference"

    def paper(prefix, value):
        return f" ({prefix}{value})" if on_reference else ""

    lines = [
        f"- run: {run['simulated_time_s']:.2f} s simulated in {run['total_steps']} steps of "
        f"{run['dt_s']:.4e} s ({run['steps_per_period']} per period), finished: "
        f"{run['finished']} (reached {run['reached_time_s']:.2f} s), {run['segments']} "
        f"segment(s), wall time {run['wall_time_s'] / 60:.1f} min ({run['wall_time_note']}), "
        f"processes: {run['np_procs'] or 1}",
        f"- particles: {run['particles_in_window_mean']:.0f} on average in the window, "
        f"{run['particles_max']} at most; size classes {run['size_classes_mm']} mm; feed "
        f"{run['feed_kg_s']:.3f} kg/s",
        f"- window: {loop['n_periods']} periods from {loop['start_in_run_s']:.3f} s to "
        f"{loop['end_in_run_s']:.3f} s of the run, steady: {loop['steady']}; ore on the decks "
        f"{loop['mean_ore_mass_kg']:.1f} kg (slice), accumulating at "
        f"{loop['accumulation_kg_s']:+.3f} kg/s (limit {loop['max_accumulation_kg_s']:.3f})",
        f"- mean F_y (DEM, slice) {w['mean_Fy_dem_N']:.1f} N against the ore's weight "
        f"{w['ore_weight_N']:.1f} N: {100 * w['relative_error']:+.2f} %",
        f"- largest upward F_y {w['max_Fy_dem_N']:.1f} N = {w['max_Fy_over_weight']:.3f} of "
        f"the weight; wedged-sphere bound m_wedged (a_peak - g) = "
        f"{w['wedged_pull_up_bound_N']:.1f} N (a_peak {w['peak_deck_acceleration_m_s2']:.2f} "
        f"m/s2)",
        "- F_y spectrum (model frame, full machine, amplitudes): mean "
        f"{sp['mean'] / 1e3:.2f} kN; " + ", ".join(
            f"{k} {v / 1e3:.2f} kN" for k, v in sp.items() if k.endswith("X"))
        + f"; largest at {sp['largest_order']:g}X",
        f"- mean force, model frame, full machine: F_x {chk['mean_force_model']['Fx_N'] / 1e3:.2f}"
        f" kN, F_y {chk['mean_force_model']['Fy_N'] / 1e3:.2f} kN, M "
        f"{chk['mean_force_model']['M_Nm'] / 1e3:.2f} kN m",
        f"- mean F_y by mesh (slice): " + ", ".join(
            f"{k} {v:.1f} N" for k, v in chk["fy_by_mesh_mean_N"].items()),
        f"- Case 1 ore ({c1['n_dumps']} dumps, full machine, {c1['particle_inertia']}): "
        f"M_ore {c1['M_ore_kg']:.1f} kg{paper('Table 4: ', TABLE4_ORE.M_ore)}, I_ore "
        f"{c1['I_ore_kg_m2']:.0f} kg m2{paper('', f'{TABLE4_ORE.I_ore:.0f}')}, a_ore "
        f"{c1['a_ore_m']:.4f} m{paper('', TABLE4_ORE.a_ore)}, h_ore {c1['h_ore_m']:.4f} m"
        f"{paper('', TABLE4_ORE.h_ore)}; spheres in "
        f"slots {c1['in_slots_count_mean']:.0f} ({c1['in_slots_mass_slice_kg_mean']:.1f} kg "
        f"of the slice)",
        "- partition (share of each class's leavers over the upper deck's end; over the "
        "lower deck's end of those that reached it):",
    ]
    for c in m["partition"]["classes"]:
        up = c["upper_deck_partition"]
        lo = c["lower_deck_partition"]
        lines.append(f"  - {c['diameter_mm']:g} mm: over upper {c['left_over_upper']}, over "
                     f"lower {c['left_over_lower']}, through lower {c['passed_lower']}; "
                     f"upper {'-' if up is None else f'{up:.3f}'}, lower "
                     f"{'-' if lo is None else f'{lo:.3f}'}")
    mb = m["partition"].get("mass_balance")
    if mb is not None and "particles_lost" in mb:
        lines.append(
            f"- ledger {mb['from_s']:.2f}-{mb['to_s']:.2f} s (particle by particle): fed "
            f"{mb['particles_fed']} (the log's count: {mb['particles_inserted_by_log']}; "
            f"configured {mb['particles_configured']:.1f}), "
            f"lost {mb['particles_lost']}, counted twice {mb['particles_counted_twice']}; fed "
            f"mass {mb['feed_mass_relative_difference']:+.2%} of the configured; the window's "
            "products per class:")
        for c in mb["classes"]:
            lines.append(
                f"  - {c['diameter_mm']:g} mm: in the box {c['in_box_start']} -> "
                f"{c['in_box_end']}, over upper {c['left_over_upper']}, over lower "
                f"{c['left_over_lower']}, through lower {c['passed_lower']}; fed "
                f"{c['fed_counted']} ({c['relative_difference']:+.2%} of the configured rate, "
                f"share {c['binomial_sigmas_of_share']:+.2f} binomial sigmas)")
    return "\n".join(lines)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        raise SystemExit(2)
    print(summary(sys.argv[1]))
