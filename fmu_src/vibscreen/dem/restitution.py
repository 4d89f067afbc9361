"""Measured restitution at a given time step: what a larger step costs in contact physics.

``python -m vibscreen.dem.restitution CONFIG [STEPS_PER_PERIOD ...]`` runs, for every size
class of the configuration and two impact speeds, one sphere dropped on a wall mesh and
a head-on pair of equal spheres (no gravity, Table 1 materials of the configuration),
and prints the rebound ratio against the configured coefficients. Hertz with damping is
integrated in steps, so the measured ratio drifts from the target as the step grows.
"""
from __future__ import annotations

import math
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from . import geometry as g
from .config import DemConfig, load_config
from .input_deck import CONTACT_MODEL, GRANULAR_PREAMBLE, contact_keywords, materials_block
from .runner import liggghts_executable

_BOX = """\
region d block -0.5 0.5 -0.1 1.5 -0.5 0.5 units box
create_box 2 d
neighbor 0.006 bin
neigh_modify delay 0
"""
_IMPACTS = """\
fix w all mesh/surface file plane.stl type 2
fix wg all wall/gran {model} mesh n_meshes 1 meshes w{keywords}
create_atoms 1 single 0.0 {y_wall} 0.0 units box
create_atoms 1 single 0.2 0.2 0.0 units box
create_atoms 1 single 0.2 {y_pair} 0.0 units box
set atom 1 diameter {d} density {rho} vy -{v}
set atom 2 diameter {d} density {rho} vy {v}
set atom 3 diameter {d} density {rho} vy -{v}
fix integr all nve/sphere
variable v1 equal vy[1]
variable v2 equal vy[2]
variable v3 equal vy[3]
thermo_style custom step v_v1 v_v2 v_v3
thermo {n}
run {n}
"""
_ROW = re.compile(r"^\s*\d+\s+([-+0-9.eE]+)\s+([-+0-9.eE]+)\s+([-+0-9.eE]+)\s*$")


def measure(cfg: DemConfig, diameter_m: float, speed_m_s: float, dt_s: float) -> tuple[float, float]:
    """(e_wall, e_pp) measured after one impact each (60 ms, long after contact ends)."""
    exe = liggghts_executable()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        g.write_ascii_stl(str(tmp / "plane.stl"), "plane", g.rectangle_triangles(
            (-0.5, 0.0, -0.5), (-0.5, 0.0, 0.5), (0.5, 0.0, 0.5), (0.5, 0.0, -0.5)))
        n = int(math.ceil(0.06 / dt_s))
        text = GRANULAR_PREAMBLE + _BOX + materials_block(cfg, dt_s) + _IMPACTS.format(
            y_wall=repr(0.5 * diameter_m + 1e-4), y_pair=repr(0.2 + diameter_m + 2e-4),
            d=repr(diameter_m), rho=cfg.density_kg_m3, v=repr(speed_m_s), n=n,
            model=CONTACT_MODEL, keywords=contact_keywords(cfg))
        (tmp / "in.rest").write_text(text)
        out = subprocess.run([exe, "-in", "in.rest"], cwd=tmp, capture_output=True, text=True)
        if out.returncode != 0:
            raise RuntimeError(f"LIGGGHTS failed: {out.stdout[-1500:]}")
        rows = [m.groups() for m in map(_ROW.match, out.stdout.splitlines()) if m]
        v1, v2, v3 = (float(v) for v in rows[-1])
    return v1 / speed_m_s, (v3 - v2) / (2.0 * speed_m_s)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    cfg = load_config(argv[0])
    spps = [int(a) for a in argv[1:]] or [cfg.steps_per_period]
    print(f"targets: e_wall {cfg.restitution_pw}, e_pp {cfg.restitution_pp}")
    for spp in spps:
        dt = cfg.period_s / spp
        for c in cfg.size_classes:
            tr = cfg.rayleigh_time_s(c.diameter_m)
            for v in (0.3, 3.7):  # resting contacts; feed landing after 0.7 m of fall
                ew, epp = measure(cfg, c.diameter_m, v, dt)
                print(f"T/{spp} (dt {dt:.3e} s = {dt / tr:.1%} of Rayleigh) d "
                      f"{c.diameter_m * 1e3:4.0f} mm v {v} m/s: e_wall {ew:.4f} "
                      f"({ew / cfg.restitution_pw - 1:+.1%}), e_pp {epp:.4f} "
                      f"({epp / cfg.restitution_pp - 1:+.1%})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
