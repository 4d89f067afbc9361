"""Short DEM runs that each change one thing of a base configuration, and what it does to
the bed: its speed along the deck, its mass, its depth and the force it puts on the deck.

``python -m vibscreen.dem.probe PROBES.toml RUN_ROOT [--only NAME ...] [--np N]``

PROBES.toml names a base configuration (relative to itself), the time from which the
measurement window runs, and a list of variants, each a name, a note and a table of
dotted keys that override the base (``"materials.youngs_wall_pa" = 5e6``). Each variant
runs in RUN_ROOT/<name> from its own rendered configuration (kept there, so the run
repeats from its folder); a finished variant is measured again, not rerun. The results go
next to PROBES.toml as <stem>_results.json (every number, every setting) and
<stem>_results.md (the table).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from pathlib import Path

import numpy as np

from .config import ConfigError, DemConfig, load_config, merged, read_raw
from .run_folder import DONE_FILE, RunError, dump_files, read_dump, read_run
from .runner import run
from ..files import toml_value, write_text_atomically
from .spectra import spectrum_multiples, weight_check
from .transport import DeckMotion, throw_number, transport_speed

__all__ = ["measure", "load_probes", "toml_text", "main"]


def toml_text(data: dict, prefix: str = "") -> str:
    """A configuration dict (tables of scalars and lists) as TOML."""
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    out = []
    if prefix and scalars:
        out.append(f"[{prefix}]")
    out += [f"{k} = {toml_value(v)}" for k, v in scalars.items()]
    if out:
        out.append("")
    for k, v in tables.items():
        out.append(toml_text(v, f"{prefix}.{k}" if prefix else k))
    return "\n".join(out)


def _override(raw: dict, dotted: dict, where: str) -> dict:
    nested: dict = {}
    for key, value in dotted.items():
        parts = key.split(".")
        node = nested
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    for key in dotted:
        node = raw
        for p in key.split(".")[:-1]:
            node = node.get(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"{where}: '{key}' goes through a value, not a table")
    return merged(raw, nested)


def load_probes(path: str | Path) -> tuple[dict, list[dict]]:
    path = Path(path)
    with open(path, "rb") as fh:
        spec = tomllib.load(fh)
    for key in ("base", "measure_from_s", "variant"):
        if key not in spec:
            raise ConfigError(f"{path}: '{key}' is missing")
    base = (path.parent / spec["base"]).resolve()
    base_raw = read_raw(base)
    variants = []
    names = set()
    for k, v in enumerate(spec["variant"]):
        name = v.get("name")
        if not isinstance(name, str) or not name.replace("_", "").isalnum():
            raise ConfigError(f"{path}: variant {k} has name {name!r}; expected letters, "
                              "digits and underscores")
        if name in names:
            raise ConfigError(f"{path}: variant name {name!r} is used twice")
        names.add(name)
        raw = _override(base_raw, v.get("set", {}), f"{path} variant {name}")
        raw["run"]["name"] = f"{base_raw['run']['name']}_{name}"
        variants.append(dict(name=name, note=v.get("note", ""), set=v.get("set", {}),
                             raw=raw))
    return dict(path=str(path), base=str(base), measure_from_s=float(spec["measure_from_s"]),
                region_x_m=spec.get("region_x_m", [0.8, None])), variants


def measure(run_dir: Path, cfg: DemConfig, t0_s: float, region_x_m=(0.8, None)) -> dict:
    """The bed of one run from t0 to its end."""
    data = read_run(run_dir)
    spp = cfg.steps_per_period // data.nout
    keep = np.flatnonzero(data.t_center_s >= t0_s)
    n_per = keep.size // spp
    sl = slice(int(keep[-n_per * spp]), None)
    fy, mass = data.fy_dem_n[sl], data.ore_mass_kg[sl]
    t = data.t_center_s[sl]
    wc = weight_check(fy, mass, cfg.gravity_m_s2)
    spec = spectrum_multiples(fy, spp, orders=(1, 2, 3))
    accumulation = float(np.polyfit(t, mass, 1)[0])
    # the bed in a region away from the feed zone and the discharge end
    x_lo = region_x_m[0]
    x_hi = region_x_m[1] if region_x_m[1] is not None else cfg.upper.discharge_x_m - 0.3
    tb, cb, sb = math.tan(cfg.slope_rad), math.cos(cfg.slope_rad), math.sin(cfg.slope_rad)
    per_length, depths, speeds = [], [], []
    t_end = float(data.t_center_s[-1]) + 0.5 * data.nout * data.dt_s
    prev = None
    for step, path in sorted(dump_files(run_dir).items()):
        if step * cfg.dt_s < t0_s:
            continue
        d = read_dump(path)
        if d["x"].size == 0:
            continue
        height = (d["y"] - (cfg.upper.y_feed_m - d["x"] * tb)) * cb   # above the upper deck
        on = (d["x"] >= x_lo) & (d["x"] <= x_hi) & (height > -cfg.deck_thickness_m) & (
            height < cfg.band_above_upper_m)
        m = d["mass"][on]
        if m.sum() == 0:
            continue
        per_length.append(float(m.sum() / ((x_hi - x_lo) / cb)))
        depths.append(float(np.sum(m * height[on]) / m.sum()))
        # speed from displacements between dumps: a whole number of periods apart (the
        # probe configurations dump every 4 periods), so the hop cycle cancels
        # (the particles in the region at the earlier dump, wherever they are at the next)
        s_along = d["x"] * cb - d["y"] * sb
        everywhere = dict(zip(d["id"].astype(int), s_along))
        if prev is not None:
            common = [i for i in prev[1] if i in everywhere]
            if common:
                ds = np.array([everywhere[i] - prev[1][i][0] for i in common])
                w = np.array([prev[1][i][1] for i in common])
                speeds.append(float(np.sum(w * ds) / w.sum() / (step - prev[0]) / cfg.dt_s))
        prev = (step, dict(zip(d["id"][on].astype(int), zip(s_along[on], d["mass"][on]))))
    # throughput: particles through the outlets in the window
    left = 0.0
    for name in ("upper", "lower", "under"):
        dia = _outlet_diameters_in(run_dir, name, cfg, t[0], t_end)
        left += float(np.sum(cfg.particle_mass_kg(1.0) * dia ** 3))
    outflow = left / (t_end - t[0])
    mean_d = sum(c.mass_fraction * c.diameter_m for c in cfg.size_classes) / cfg.kept_mass_fraction
    r = 0.5 * mean_d
    monolayer_kg_m2 = cfg.particle_mass_kg(mean_d) / (2.0 * math.sqrt(3.0) * r * r)
    lin = float(np.mean(per_length)) if per_length else float("nan")
    motion = DeckMotion.from_config(cfg)
    return dict(
        window_s=[float(t[0]), float(t_end)], n_periods=int(n_per),
        ore_mass_kg=float(mass.mean()), accumulation_kg_s=accumulation,
        feed_kg_s=cfg.mass_flow_kg_s, outflow_kg_s=outflow,
        residence_s=float(mass.mean()) / outflow if outflow > 0 else None,
        speed_along_deck_m_s=float(np.mean(speeds)) if speeds else None,
        speed_spread_m_s=float(np.std(speeds)) if speeds else None,
        speed_from_flow_m_s=outflow / lin if lin > 0 else None,
        mass_per_length_kg_m=lin, layers=lin / (monolayer_kg_m2 * cfg.width_m),
        region_x_m=[x_lo, x_hi], n_dumps=len(speeds),
        mean_Fy_over_weight=-wc["mean_Fy_dem_N"] / wc["ore_weight_N"] if wc["ore_weight_N"] else None,
        max_upward_Fy_N=wc["max_Fy_dem_N"],
        Fy_1X_over_weight=spec.get("1X", float("nan")) / wc["ore_weight_N"],
        Fy_2X_over_weight=spec.get("2X", float("nan")) / wc["ore_weight_N"],
        throw_number=throw_number(motion, cfg.gravity_m_s2),
        theory_free_flight_m_s=transport_speed(motion, cfg.friction_pw, "stick",
                                               cfg.gravity_m_s2),
    )


def _outlet_diameters_in(run_dir: Path, name: str, cfg: DemConfig, t0: float, t1: float):
    # the outlet logs carry the time of each crossing (writeTime); count those in [t0, t1]
    import glob
    out = []
    for seg in sorted(run_dir.glob("seg[0-9][0-9]")):
        for p in sorted(glob.glob(str(seg / f"out_{name}.txt*"))):
            with open(p) as fh:
                header = fh.readline().lstrip("#").split("(")[0].split()
                kd, kt = header.index("diameter"), header.index("time")
                for line in fh:
                    f = line.split()
                    if f and not line.startswith("#") and t0 <= float(f[kt]) <= t1:
                        out.append(float(f[kd]))
    return np.array(out)


def _table(spec: dict, rows: list[dict]) -> str:
    base = next((r for r in rows if r["name"] == "base"), None)
    lines = [f"Probes of `{Path(spec['path']).name}` on `{Path(spec['base']).name}`, measured "
             f"from {spec['measure_from_s']} s to the end of each run "
             "(`python -m vibscreen.dem.probe`; every number in the JSON beside this file).",
             "",
             "| variant | ore on decks (kg) | speed along deck (m/s) | vs base | speed from flow (m/s) "
             "| layers | residence (s) | mean F_y / weight | largest upward F_y (N) | 1X / weight "
             "| theory (m/s) | wall (min) | what changed |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        m = r["measured"]
        rel = ("" if base is None or r is base else
               f"{m['speed_along_deck_m_s'] / base['measured']['speed_along_deck_m_s'] - 1:+.1%}")
        lines.append(
            f"| {r['name']} | {m['ore_mass_kg']:.1f} | {m['speed_along_deck_m_s']:.3f} | {rel} "
            f"| {m['speed_from_flow_m_s']:.3f} | {m['layers']:.2f} | {m['residence_s']:.2f} "
            f"| {m['mean_Fy_over_weight']:.3f} | {m['max_upward_Fy_N']:.2f} "
            f"| {m['Fy_1X_over_weight']:.3f} | {m['theory_free_flight_m_s']:.3f} "
            f"| {r['wall_time_s'] / 60:.1f} | {r['note']} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vibscreen.dem.probe",
                                description=__doc__.splitlines()[0])
    p.add_argument("probes", help="probe file, e.g. dem_tables/probes/bed.toml")
    p.add_argument("run_root", help="folder for the runs (one subfolder per variant)")
    p.add_argument("--only", nargs="*", default=None, help="run only these variants")
    p.add_argument("--np", type=int, default=1, dest="np_procs")
    a = p.parse_args(argv)
    try:
        spec, variants = load_probes(a.probes)
    except (ConfigError, OSError, tomllib.TOMLDecodeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    root = Path(a.run_root)
    root.mkdir(parents=True, exist_ok=True)
    probes = Path(a.probes)
    out_json = probes.with_name(probes.stem + "_results.json")
    results = json.loads(out_json.read_text()) if out_json.exists() else {}
    for v in variants:
        if a.only is not None and v["name"] not in a.only:
            continue
        run_dir = root / v["name"]
        run_dir.mkdir(exist_ok=True)
        cfg_path = run_dir / "config.toml"
        if not cfg_path.exists():
            write_text_atomically(cfg_path, f"# {v['name']}: {v['note']}\n" + toml_text(v["raw"]))
        cfg = load_config(cfg_path)
        try:
            if not (run_dir / DONE_FILE).exists():
                run(cfg_path, run_dir, np_procs=a.np_procs, echo=lambda s: print(s, flush=True))
        except RunError as exc:
            print(f"error in variant {v['name']}: {exc}", file=sys.stderr)
            return 1
        done = json.loads((run_dir / DONE_FILE).read_text())
        m = measure(run_dir, cfg, spec["measure_from_s"], tuple(spec["region_x_m"]))
        results[v["name"]] = dict(name=v["name"], note=v["note"], set=v["set"], measured=m,
                                  wall_time_s=done["wall_time_s"], np_procs=done["np_procs"])
        print(f"{v['name']}: speed {m['speed_along_deck_m_s']:.3f} m/s, ore "
              f"{m['ore_mass_kg']:.1f} kg, layers {m['layers']:.2f}", flush=True)
        write_text_atomically(out_json, json.dumps(results, indent=1))
    rows = [results[v["name"]] for v in variants if v["name"] in results]
    write_text_atomically(probes.with_name(probes.stem + "_results.md"), _table(spec, rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
