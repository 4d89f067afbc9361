"""A small crushing circuit as a system of FMUs, run by fmpy and by libcosim: feeder ->
screen (Case 2) -> crusher, the feeder interlocked on the screen's stroke.

    python examples/crushing_circuit.py [--stop 90] [--dem-table production_19mm] [--png docs/crushing_circuit.png]

The system is examples/plant/OspSystemStructure.xml, run twice from the same file: by the
fmpy master of examples/plant/master.py (Jacobi, a loop of a dozen lines) and by libcosim
(libcosimpy, fixed-step). The feeder starts stopped and ramps to 939 t/h in 5 s; the
screen (ore_mode 2, constant speed, starting in the empty screen's steady state: its feed
at initialisation is the stopped feeder's) fills its decks with the feed by the DEM runs'
holdup-outflow law, and the ore force it carries follows the ore on the decks
(vibscreen.products, vibscreen.dem_replay.DemTableFamily); it splits its outflow by the
runs' partition; its oversize feeds the crusher, whose power follows Bond's law. The screen's stroke at A goes back to the feeder: out of its band, the
feeder trips (tests/test_plant.py trips it). A second fmpy run with the vertical spring
at A weakened to 40 % shows what a plant would see of that damage: the stroke hardly
moves (the interlock stays blind), the dynamic force at A drops.

What the screen cannot honestly give, it does not: the DEM runs simulated only the feed's
classes of 19 mm and up (the default family; 21 mm and up in the coarse "production"), so
the 22 % below (48 %) are passed on as one stream (unsimulated_rate) instead of being
split, and carry no force.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PLANT = ROOT / "examples" / "plant"
sys.path.insert(0, str(PLANT))
OSP = PLANT / "OspSystemStructure.xml"
RECORD = ["feeder.feed_rate", "screen.ore_holdup", "screen.oversize_rate",
          "screen.middlings_rate", "screen.undersize_rate", "screen.unsimulated_rate",
          "screen.stroke_A", "screen.stroke_B", "screen.A.F_y", "screen.B.F_y",
          "crusher.power", "crusher.product_rate"]
_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"


def write_osp(fmu_dir: Path, overrides: dict) -> Path:
    """OSP file next to the FMUs, with {simulator: {variable: value}} set as initial values."""
    ET.register_namespace("", _NS)
    tree = ET.parse(OSP)
    for sim in tree.getroot().iter(f"{{{_NS}}}Simulator"):
        values = overrides.get(sim.get("name"), {})
        if not values:
            continue
        ivs = sim.find(f"{{{_NS}}}InitialValues")
        if ivs is None:
            ivs = ET.SubElement(sim, f"{{{_NS}}}InitialValues")
        for var, value in values.items():
            for iv in ivs.findall(f"{{{_NS}}}InitialValue"):
                if iv.get("variable") == var:
                    ivs.remove(iv)
            kind, text = {bool: ("Boolean", str(value).lower()), int: ("Integer", str(value)),
                          float: ("Real", repr(value)), str: ("String", value)}[type(value)]
            iv = ET.SubElement(ivs, f"{{{_NS}}}InitialValue", variable=var)
            ET.SubElement(iv, f"{{{_NS}}}{kind}", value=text)
    out = Path(fmu_dir) / "OspSystemStructure.xml"
    tree.write(out, encoding="utf-8", xml_declaration=True)
    return out


def run_fmpy(osp: Path, stop_s: float, every: int, overrides: dict | None = None) -> dict:
    from master import system_from_osp
    system, step_s = system_from_osp(osp, osp.parent, overrides)
    try:
        return system.run(stop_s, step_s, RECORD, every=every)
    finally:
        system.close()


def run_libcosim(osp: Path, stop_s: float, every: int) -> dict:
    cmd = [sys.executable, str(PLANT / "run_libcosim.py"), str(osp), repr(stop_s), str(every),
           json.dumps(RECORD)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"libcosim run failed ({proc.returncode}):\n{proc.stderr[-2000:]}"
                           f"\n{proc.stdout[-2000:]}")
    line = [s for s in proc.stdout.splitlines() if s.startswith("{")][-1]
    return {k: np.asarray(v, dtype=float) for k, v in json.loads(line).items()}


def key_numbers(res: dict, f_hz: float = 15.75) -> dict:
    t = res["time"]
    last = t > t[-1] - 1.0 / f_hz - 1e-9
    tripped = np.flatnonzero(np.diff(res["feeder.feed_rate"]) < -1e-9)
    return dict(
        t_end_s=float(t[-1]),
        feed_t_h=float(res["feeder.feed_rate"][-1] * 3.6),
        holdup_kg=float(res["screen.ore_holdup"][-1]),
        oversize_t_h=float(res["screen.oversize_rate"][-1] * 3.6),
        middlings_t_h=float(res["screen.middlings_rate"][-1] * 3.6),
        unsimulated_t_h=float(res["screen.unsimulated_rate"][-1] * 3.6),
        stroke_A_mm=float(res["screen.stroke_A"][-1] * 1e3),
        stroke_B_mm=float(res["screen.stroke_B"][-1] * 1e3),
        F_A_y_amp_kN=float(np.abs(res["screen.A.F_y"][last]).max() / 1e3),
        F_B_y_amp_kN=float(np.abs(res["screen.B.F_y"][last]).max() / 1e3),
        crusher_kW=float(res["crusher.power"][-1] / 1e3),
        trip_s=float(t[tripped[0]]) if tripped.size else None)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=90.0, help="simulated time, s")
    ap.add_argument("--every", type=int, default=2, help="record every this many 1 ms steps")
    ap.add_argument("--dem-table", default=None,
                    help="the screen's DEM table or family (default: the system file's)")
    ap.add_argument("--fmu-dir", type=Path, default=ROOT / "dist")
    ap.add_argument("--png", type=Path, default=ROOT / "docs" / "crushing_circuit.png")
    args = ap.parse_args(argv)
    result = run(args.stop, args.every, args.dem_table, args.fmu_dir)
    plot(result, args.png)
    print(f"wrote {args.png}")


def run(stop_s, every, dem_table, fmu_dir, echo=print, weakened_share=0.4):
    from build_plant import build_plant
    fmu_dir = Path(fmu_dir)
    build_plant(fmu_dir)
    if dem_table is None:
        from master import read_osp
        dem_table = read_osp(OSP)["simulators"]["screen"]["initial_values"]["dem_table"]
    osp = write_osp(fmu_dir, {"screen": {"dem_table": dem_table}})
    fm = run_fmpy(osp, stop_s, every)
    lc = run_libcosim(osp, stop_s, every)
    diff = {name: float(np.abs(fm[name] - lc[name]).max() / max(np.abs(fm[name]).max(), 1e-300))
            for name in RECORD}
    from fmpy import read_model_description
    k_ay = next(v.start for v in read_model_description(str(fmu_dir / "VibratingScreen.fmu"))
                .modelVariables if v.name == "K_ay")
    weak = run_fmpy(osp, stop_s, every, {"screen": {"K_ay": weakened_share * float(k_ay)}})
    nominal, weakened = key_numbers(fm), key_numbers(weak)
    echo(f"crushing circuit, {stop_s:g} s at 1 ms steps, screen on DEM table {dem_table!r}")
    echo(f"{'':34s} {'nominal':>10s} {'K_ay ' + format(weakened_share, '.0%'):>10s}")
    for key, label in (("feed_t_h", "feed at the end (t/h)"), ("holdup_kg", "ore on the decks (kg)"),
                       ("oversize_t_h", "oversize to the crusher (t/h)"),
                       ("middlings_t_h", "middlings (t/h)"),
                       ("unsimulated_t_h", "unsimulated, not split (t/h)"),
                       ("stroke_A_mm", "stroke at A (mm)"), ("stroke_B_mm", "stroke at B (mm)"),
                       ("F_A_y_amp_kN", "|F_A,y| last period (kN)"),
                       ("F_B_y_amp_kN", "|F_B,y| last period (kN)"),
                       ("crusher_kW", "crusher power (kW)"), ("trip_s", "feeder tripped at (s)")):
        a, b = nominal[key], weakened[key]
        fmt = lambda v: "-" if v is None else f"{v:10.2f}"   # noqa: E731
        echo(f"{label:34s} {fmt(a):>10s} {fmt(b):>10s}")
    worst = max(diff, key=diff.get)
    echo(f"fmpy and libcosim agree: largest difference {diff[worst]:.1e} of the signal's "
         f"range ({worst})")
    return dict(fmpy=fm, libcosim=lc, weakened=weak, diff=diff, nominal=nominal,
                weakened_numbers=weakened, weakened_share=weakened_share, dem_table=dem_table)


def _per_period_peak(t, x, f_hz=15.75):
    k = np.floor(t * f_hz).astype(int)
    ends = np.flatnonzero(np.diff(k)) + 1
    return t[ends - 1], np.array([np.abs(seg).max() for seg in np.split(x, ends)[:-1]])


def plot(result, png):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fm, lc, weak = result["fmpy"], result["libcosim"], result["weakened"]
    t = fm["time"]
    fig, axes = plt.subplots(4, 1, figsize=(9, 9.5), sharex=True)
    share = f"K_ay at {result['weakened_share']:.0%}"
    for name, label in (("feeder.feed_rate", "feed"), ("screen.oversize_rate", "oversize"),
                        ("screen.unsimulated_rate", "unsimulated classes, not split")):
        axes[0].plot(t, fm[name] * 3.6, label=f"{label} (fmpy)")
        axes[0].plot(lc["time"], lc[name] * 3.6, ls="--", color="k", lw=0.8,
                     label=f"{label} (libcosim)")
    axes[0].set_ylabel("t/h")
    axes[1].plot(t, fm["screen.ore_holdup"] / 1e3, label="ore on the decks (t)")
    axes[1].set_ylabel("ore on the decks (t)")
    ax = axes[1].twinx()
    ax.plot(t, fm["crusher.power"] / 1e3, color="C3", label="crusher power (kW)")
    ax.set_ylabel("crusher (kW)", color="C3")
    ok = t > 0.1                  # the first period has no full stroke window (output 0)
    axes[2].plot(t[ok], fm["screen.stroke_A"][ok] * 1e3, label="nominal")
    axes[2].plot(t[ok], weak["screen.stroke_A"][ok] * 1e3, color="grey", label=share)
    axes[2].set_ylabel("stroke at A (mm)")
    axes[2].set_ylim(bottom=0.0)
    for res, colour, label in ((fm, "C0", "nominal"), (weak, "grey", share)):
        tp, peak = _per_period_peak(res["time"], res["screen.A.F_y"])
        axes[3].plot(tp, peak / 1e3, color=colour, label=label)
    axes[3].set_ylabel("|F_A,y| per period (kN)")
    axes[3].set_xlabel("t (s)")
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc="best")
    fig.suptitle(f"Feeder -> screen (Case 2, table {result['dem_table']!r}) -> crusher, by fmpy "
                 "and libcosim;\na spring at A at 40 % leaves the stroke interlock blind but not "
                 "the support force", fontsize=10)
    fig.tight_layout()
    Path(png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=120)


if __name__ == "__main__":
    main()
