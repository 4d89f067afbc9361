"""Render the LIGGGHTS input deck and the STL meshes of one run from its configuration.

The run folder gets: meshes/*.stl, in.liggghts (fresh start) or in.resume.<k> (continuing
from a restart file), and run_info.json with everything post-processing needs to know
about the frames, the motion and the outlets.

Deck motion: the meshes move (fix move/mesh viblin + vibrot). LIGGGHTS evaluates
    u(t) = C cos(Omega t + phase)
(doc of fix move/mesh, Eqs/viblin.tex), so Table 2 is applied in that convention:
x_dem(t) = X0/2 cos(Omega t + phi_x), y_dem(t) = Y0/2 cos(Omega t + phi_y) and the
rotation about z (counter-clockwise in the DEM frame) Theta0/2 cos(Omega t + phi_theta)
about the screen's cm, which moves with the translation (the rotation fix comes second, so
its origin is carried by the translations).
"""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from string import Template

from ..files import write_text_atomically
from . import geometry as g
from .config import DemConfig

__all__ = ["render_run", "outlet_layout", "RUN_INFO_VERSION", "deck_frame_commands",
           "moving_mesh_commands", "GRANULAR_PREAMBLE", "granular_preamble", "MATERIALS",
           "materials_block", "CONTACT_MODEL", "contact_model", "contact_keywords",
           "screen_meshes"]

RUN_INFO_VERSION = 1
MESH_NAMES = ("upper", "lower", "walls")  # the meshes bolted to the screen; forces summed

# Every deck of the project starts so: granular spheres, no Newton's third law across
# processes (the meshes need it off), SI units, and soft_particles for the walls' 5e5 Pa.
def granular_preamble(boundary: str = "f f f") -> str:
    return f"""\
atom_style      granular
atom_modify     map array
boundary        {boundary}
newton          off
communicate     single vel yes
units           si
soft_particles  yes
"""


GRANULAR_PREAMBLE = granular_preamble()

# Hertz-Mindlin with CDT rolling friction (Table 1). limitForce drops the attractive normal
# force the damping term gives while a contact separates (off in LIGGGHTS by default).
CONTACT_MODEL = "model hertz tangential history rolling_friction cdt"


def contact_keywords(cfg: DemConfig) -> str:
    """Model keywords: after the models in pair_style, after the meshes in wall/gran."""
    return " limitForce on" if cfg.limit_force else ""


def contact_model(cfg: DemConfig) -> str:
    """The pair style's model with its keywords."""
    return CONTACT_MODEL + contact_keywords(cfg)

# Table 1 materials (type 1 particles, type 2 walls) and Hertz-Mindlin with CDT rolling
# friction, with the time step.
MATERIALS = Template("""\
fix m1 all property/global youngsModulus peratomtype $E_p $E_w
fix m2 all property/global poissonsRatio peratomtype $nu $nu
fix m3 all property/global coefficientRestitution peratomtypepair 2 $e_pp $e_pw $e_pw $e_pw
fix m4 all property/global coefficientFriction peratomtypepair 2 $mu_pp $mu_pw $mu_pw $mu_pw
fix m5 all property/global coefficientRollingFriction peratomtypepair 2 $mur $mur $mur $mur

pair_style gran $contact
pair_coeff * *
timestep        $dt
""")


def materials_block(cfg: DemConfig, dt_s: float) -> str:
    """The MATERIALS lines for a configuration's Table 1 values and a time step."""
    return MATERIALS.substitute(
        E_p=f"{cfg.youngs_particle_pa:.9g}", E_w=f"{cfg.youngs_wall_pa:.9g}",
        nu=f"{cfg.poisson:.9g}", e_pp=f"{cfg.liggghts_restitution_pp:.9g}",
        e_pw=f"{cfg.liggghts_restitution_pw:.9g}", mu_pp=f"{cfg.friction_pp:.9g}",
        mu_pw=f"{cfg.friction_pw:.9g}", mur=f"{cfg.rolling_friction:.9g}", dt=f"{dt_s:.12g}",
        contact=contact_model(cfg))


_HEADER = Template("""\
# LIGGGHTS input rendered by vibscreen.dem.input_deck from $config_path
# configuration: $name   (do not edit: re-render from the configuration instead)
$preamble""")

_CREATE = Template("""\
region          domain block $xlo $xhi $ylo $yhi $zlo $zhi units box
create_box      2 domain
""")

_RESTART = Template("""\
read_restart    $restart_file
newton          off
""")

_BODY = Template("""\
neighbor        $skin bin
neigh_modify    delay 0$binsize

$materials
$gravity

$meshes
$movers
# outlets: transparent planes; particles crossing them are logged and deleted
fix out_upper all mesh/surface/planar file meshes/out_upper.stl type 2
fix out_lower all mesh/surface/planar file meshes/out_lower.stl type 2
fix out_under all mesh/surface/planar file meshes/out_under.stl type 2
fix flow_upper all massflow/mesh mesh out_upper vec_side 1.0 0.0 0.0 count once file $seg_dir/out_upper.txt writeTime screen no delete_atoms yes
fix flow_lower all massflow/mesh mesh out_lower vec_side 1.0 0.0 0.0 count once file $seg_dir/out_lower.txt writeTime screen no delete_atoms yes
fix flow_under all massflow/mesh mesh out_under vec_side 0.0 -1.0 0.0 count once file $seg_dir/out_under.txt writeTime screen no delete_atoms yes

# feed
fix pts1 all particletemplate/sphere 15485863 atom_type 1 density constant $rho radius constant $r1
$templates
fix pdd all particledistribution/discrete/massbased $seed_dist $n_classes $dist_pairs
fix inface all mesh/surface/planar file meshes/inlet.stl type 2
$insertion

fix integr all nve/sphere

# ore "on the decks": between the lower deck's underside and a band above the upper deck
variable ondeck atom "(x>=0.0)*(x<=$xd)*(y>($yl0-$tan_b*x-$below))*(y<($yu0-$tan_b*x+$band))"
variable mdeck atom "mass*v_ondeck"
compute mdeck all reduce sum v_mdeck
variable nall equal atoms

# forces: every step sampled, averaged over each output interval (no aliasing)
fix forces all ave/time 1 $nout $nout f_upper[1] f_upper[2] f_upper[6] $lower_columns f_walls[1] f_walls[2] f_walls[6] f_upper[7] f_upper[8] file $seg_dir/forces.txt
fix masses all ave/time $nout 1 $nout c_mdeck v_nall file $seg_dir/mass.txt

dump parts all custom $dump_every $seg_dir/dump.*.txt $dump_columns
dump_modify parts pad 10

restart         $restart_every restart/a.restart restart/b.restart
thermo_style    custom step atoms ke cpu
thermo          $thermo
thermo_modify   lost ignore norm no flush yes
${runs}write_restart   restart/final.restart
""")


def deck_frame_commands(cfg: DemConfig) -> str:
    """Gravity plus the frame's inertial forces, for meshes at rest in the deck frame.

    In the frame of the screen (translation a_C(t) of its cm, rotation theta(t) about it)
    a particle feels g rotated by -theta, -a_C and the Euler term -theta'' k x (r - C).
    Left out: rotating a_C by theta (|theta a_C| < 4e-3 m/s2), the centrifugal term
    (theta'^2 |r - C| < 3e-4 m/s2) and Coriolis (2 theta' |v| < 1e-2 m/s2 at 0.5 m/s);
    together below 0.1 % of g.
    """
    om = 2.0 * math.pi * cfg.frequency_hz
    hs = cfg.motion_harmonics

    def series(coef, phase, digits: int = 12) -> str:
        # sum_k c_k cos(k Omega t + phase_k); with the 1X term alone this is Table 2's form
        out = ""
        for h in hs:
            c = coef(h)
            term = f"{abs(c) if out else c:.{digits}g}*cos({h.order * om:.15g}*v_tsim+{phase(h):.12g})"
            out += term if not out else ("-" if c < 0 else "+") + term
        return out

    def acceleration(amplitude, phase) -> str:
        return series(lambda h: -(h.order * om) ** 2 * amplitude(h), phase)

    theta_phase = lambda h: h.theta_phase_rad  # noqa: E731
    harmonic = dict(
        theta=series(lambda h: h.theta_amplitude_rad, theta_phase, 9),
        # accelerations of the cm and the angular acceleration: d2/dt2 of C cos(k Om t + ph)
        acx=acceleration(lambda h: h.x_amplitude_m, lambda h: h.x_phase_rad),
        acy=acceleration(lambda h: h.y_amplitude_m, lambda h: h.y_phase_rad),
        # (1X alone: -Omega^2 theta, the form the Table 2 inputs were rendered with)
        alph=(f"{-om * om:.12g}*v_theta" if len(hs) == 1 and hs[0].order == 1
              else acceleration(lambda h: h.theta_amplitude_rad, theta_phase)))
    if cfg.motion_history is not None:
        # the harmonic motion until h_on turns to 1 (run_commands), then the history's,
        # linear over each interval (one formula each: never redefined, see HISTORY_FILES)
        harmonic["alph"] = acceleration(lambda h: h.theta_amplitude_rad, theta_phase)
        harmonic = {name: f"(1.0-v_h_on)*({formula})+v_h_on*(v_{v}+v_{dv}*(v_tsim-v_h_t0))"
                    for (name, formula), (v, dv) in zip(harmonic.items(), _HISTORY_PAIRS)}
    return "\n".join([
        f"variable tsim equal step*{cfg.dt_s:.15g}",
        *(f"variable {name} equal {formula}" for name, formula in harmonic.items()),
        f"variable gx equal {-cfg.gravity_m_s2:.9g}*sin(v_theta)-v_acx",
        f"variable gy equal {-cfg.gravity_m_s2:.9g}*cos(v_theta)-v_acy",
        f"variable bfx atom mass*(v_gx+v_alph*(y-{cfg.cm_y_m:.9g}))",
        f"variable bfy atom mass*(v_gy-v_alph*(x-{cfg.cm_x_m:.9g}))",
        "fix frame all addforce v_bfx v_bfy 0.0",
    ]) + "\n"


def screen_meshes(cfg: DemConfig) -> tuple[str, ...]:
    """The meshes bolted to the screen in this run (their forces are summed)."""
    return tuple(m for m in MESH_NAMES if m == "walls" or m in cfg.decks)


def screen_mesh_commands(cfg: DemConfig) -> str:
    """The screen's meshes, each with the stress module about the empty screen's cm (the
    torque reference moves with the mesh), and the particle-wall contact on all of them."""
    meshes = screen_meshes(cfg)
    lines = [f"fix {m} all mesh/surface/stress file meshes/{m}.stl type 2 reference_point "
             f"{cfg.cm_x_m:.9g} {cfg.cm_y_m:.9g} 0.0" for m in meshes]
    lines.append(f"fix screen all wall/gran {CONTACT_MODEL} mesh n_meshes {len(meshes)} "
                 f"meshes {' '.join(meshes)}{contact_keywords(cfg)}")
    if "lower" not in meshes:
        lines.append("variable nolower equal 0.0   # no lower deck: its force columns are 0")
    return "# screen meshes; torque reference = the empty screen's cm (moves with the mesh)\n" \
        + "\n".join(lines) + "\n"


def moving_mesh_commands(cfg: DemConfig) -> str:
    om_period = cfg.period_s
    if len(cfg.motion_harmonics) != 1 or cfg.motion_harmonics[0].order != 1:
        raise ValueError("frame 'moving_mesh' renders the 1X motion only (Table 2's form); "
                         "a Fourier series of several orders runs in the deck frame")
    h = cfg.motion_harmonics[0]
    lines = []
    for mesh in screen_meshes(cfg):
        # translations first, then the rotation whose origin rides along with them
        lines.append(f"fix mvx_{mesh} all move/mesh mesh {mesh} viblin axis 1.0 0.0 0.0 order 1 "
                     f"amplitude {h.x_amplitude_m:.9g} phase {h.x_phase_rad:.12g} "
                     f"period {om_period:.12g}")
        lines.append(f"fix mvy_{mesh} all move/mesh mesh {mesh} viblin axis 0.0 1.0 0.0 order 1 "
                     f"amplitude {h.y_amplitude_m:.9g} phase {h.y_phase_rad:.12g} "
                     f"period {om_period:.12g}")
        lines.append(f"fix mvt_{mesh} all move/mesh mesh {mesh} vibrot origin {cfg.cm_x_m:.9g} "
                     f"{cfg.cm_y_m:.9g} 0.0 axis 0.0 0.0 1.0 order 1 amplitude "
                     f"{h.theta_amplitude_rad:.9g} phase {h.theta_phase_rad:.12g} "
                     f"period {om_period:.12g}")
    return "\n".join(lines) + "\n"


def outlet_layout(cfg: DemConfig) -> dict:
    """Where the outlets and the box are (DEM frame, metres)."""
    xd = cfg.upper.discharge_x_m
    low_end = g.deck_top_height_m(cfg.lower.y_feed_m, cfg.slope_rad, xd)
    up_end = g.deck_top_height_m(cfg.upper.y_feed_m, cfg.slope_rad, xd)
    split_y = 0.5 * (low_end + up_end - cfg.deck_thickness_m)
    under_y = low_end - cfg.deck_thickness_m - 0.08
    x_out = xd + 0.04
    return dict(
        x_outlet_m=x_out, split_y_m=split_y, under_y_m=under_y,
        box=dict(xlo=-0.05, xhi=x_out + 0.12, ylo=under_y - 0.10, yhi=cfg.chute_y_m + 0.35,
                 zlo=0.0, zhi=cfg.width_m),
        top_y_m=cfg.chute_y_m + 0.3,
    )


def write_meshes(cfg: DemConfig, mesh_dir: Path) -> dict:
    mesh_dir.mkdir(parents=True, exist_ok=True)
    lay = outlet_layout(cfg)
    w = cfg.width_m
    xd = cfg.upper.discharge_x_m
    y_bottom = lay["under_y_m"] + 0.02
    y_top = lay["top_y_m"]
    panel = cfg.module_length_m
    upper = g.deck_triangles(cfg.upper, cfg.deck_top)
    lower = g.deck_triangles(cfg.lower, cfg.deck_top)
    walls = g.back_wall_triangles(0.0, y_bottom, y_top, w, panel)
    if cfg.side_boundaries == "walls":
        walls = (g.wall_triangles(0.0, xd, y_bottom, y_top, 0.0, panel)
                 + g.wall_triangles(0.0, xd, y_bottom, y_top, w, panel) + walls)
    x_out = lay["x_outlet_m"]
    e = 1e-4  # keep outlet planes strictly inside the box
    out_upper = g.rectangle_triangles((x_out, lay["split_y_m"], e), (x_out, y_top, e),
                                      (x_out, y_top, w - e), (x_out, lay["split_y_m"], w - e))
    out_lower = g.rectangle_triangles((x_out, lay["under_y_m"], e), (x_out, lay["split_y_m"], e),
                                      (x_out, lay["split_y_m"], w - e),
                                      (x_out, lay["under_y_m"], w - e))
    yu = lay["under_y_m"]
    out_under = g.rectangle_triangles((-0.04, yu, e), (-0.04, yu, w - e), (x_out, yu, w - e),
                                      (x_out, yu, e))
    x0, x1 = cfg.feed_x_m
    yc = cfg.chute_y_m
    # the insertion volume is the face extruded against the feed velocity (upwards)
    inlet = g.rectangle_triangles((x0, yc, 0.01), (x1, yc, 0.01), (x1, yc, w - 0.01),
                                  (x0, yc, w - 0.01))
    counts = {}
    decks = tuple((name, tris) for name, tris in (("upper", upper), ("lower", lower))
                  if name in cfg.decks)
    for name, tris in decks + (("walls", walls),
                       ("out_upper", out_upper), ("out_lower", out_lower),
                       ("out_under", out_under), ("inlet", inlet)):
        g.write_ascii_stl(str(mesh_dir / f"{name}.stl"), name, tris)
        counts[name] = len(tris)
    return counts


INSERTION = ("fix ins all insert/stream seed {seed} distributiontemplate pdd mass {mass} "
             "massrate {rate} overlapcheck yes all_in yes vel constant 0.0 {vy} 0.0 "
             "insertion_face inface extrude_length {extrude}")


# The history's numbers reach LIGGGHTS through file-style variables, one file each (a
# value per sample interval), advanced by ``next`` between runs, which needs no setup of
# the run. The deck frame's variables are defined once, switching from the harmonic
# motion to the history when h_on (a file-style variable too) turns to 1: LIGGGHTS 3.8
# re-creates a redefined equal-style variable at the end of its list, which leaves fix
# addforce's cached index on another variable (a segfault under "pre no") and its file
# readers misplaced (a double close at exit).
HISTORY_FILES = (("h_on", "on"), ("h_t0", "t0"), ("h_th", "theta"), ("h_dth", "theta_rate"),
                 ("h_ax", "acx"), ("h_dax", "acx_rate"), ("h_ay", "acy"),
                 ("h_day", "acy_rate"), ("h_al", "alph"), ("h_dal", "alph_rate"))
_HISTORY_PAIRS = (("h_th", "h_dth"), ("h_ax", "h_dax"), ("h_ay", "h_day"), ("h_al", "h_dal"))


def run_commands(cfg: DemConfig, start_step: int, seg_dir: str = "seg00",
                 has_feed: bool = True) -> tuple[str, bool, dict]:
    """(the run commands of a segment from start_step to the end, whether the feed is on
    at its start, the files they read: {path relative to the run folder: text}).

    The harmonic motion runs in one command. A history (cfg.motion_history, samples at
    equal intervals of steps) takes over at its first sample: the deck frame's theta,
    acx, acy and alph become linear in time over each interval, their numbers read from
    files under seg_dir/motion/, and a loop runs interval by interval without LIGGGHTS'
    setup. The feed stops at cfg.feed_stop_s (the run split there, setup again).
    ``has_feed`` False: an input without the feed's insertion (a test's)."""
    total = cfg.total_steps
    stop = None if cfg.feed_stop_s is None else int(round(cfg.feed_stop_s / cfg.dt_s))
    feeding_at_start = has_feed and stop is not None and start_step < stop or (
        has_feed and stop is None)
    st = dict(p=start_step, pre=True, feeding=feeding_at_start)
    lines, files = [], {}

    def run_to(end):
        """Run from the current step to ``end``, stopping the feed on the way."""
        if st["feeding"] and stop is not None and st["p"] < stop <= end:
            lines.append(_run_line(stop, st["pre"]))
            lines.append("unfix           ins")
            st.update(feeding=False, pre=True, p=stop)
        if st["p"] < end:
            lines.append(_run_line(end, st["pre"]))
            st.update(pre=False, p=end)

    hist = cfg.motion_history
    if hist is None:
        run_to(total)
    else:
        samples = hist.steps(cfg.dt_s)
        s0, every = samples[0], samples[1] - samples[0]
        if any(b - a != every for a, b in zip(samples, samples[1:])):
            raise ValueError(f"motion history {hist.path}: samples at unequal step intervals; "
                             f"expected every {every} steps")
        k = max(0, (start_step - s0) // every)         # the interval the history starts in
        n_intervals = max(1, -(-(total - s0) // every))
        lines += _history_setup(hist, k, n_intervals, seg_dir, files, on=start_step >= s0)
        run_to(min(s0, total))
        if st["p"] < total and start_step < s0:
            lines.append("next            h_on")
        nexts = "next            " + " ".join(v for v, _ in HISTORY_FILES[1:])
        while st["p"] < total:
            begin, end = s0 + k * every, min(s0 + (k + 1) * every, total)
            stops_inside = st["feeding"] and stop is not None and st["p"] < stop <= end
            if st["p"] != begin or stops_inside or st["pre"] or end < begin + every:
                run_to(end)                            # one interval on its own
                lines.append(nexts)
                k += 1
                continue
            # whole intervals up to the one the feed stops in (or the last whole one)
            last = (total - s0) // every
            if st["feeding"] and stop is not None and stop < total:
                last = min(last, (stop - s0 - 1) // every)
            n = last - k
            if n <= 0:
                run_to(end)
                lines.append(nexts)
                k += 1
                continue
            lines += _interval_loop(n, every, nexts, label=f"h{len(lines)}")
            k += n
            st["p"] = s0 + k * every
    if st["feeding"]:
        lines += ["# the feed's state makes LIGGGHTS 3.8 refuse write_restart after a resumed "
                  "run; the final",
                  "# state is for analysis and extensions start from the a/b files, so drop "
                  "the feed first",
                  "unfix           ins"]
    return "\n".join(lines) + "\n", feeding_at_start, files


def _run_line(end: int, pre: bool) -> str:
    return f"run             {end} upto" + ("" if pre else " pre no post no")


def _history_setup(hist, k0: int, k1: int, seg_dir: str, files: dict, on: bool) -> list[str]:
    """The file-style variables of intervals k0 .. k1 - 1 (files written into ``files``),
    h_on 1 from the start (``on``) or after one ``next``."""
    t = hist.t_s
    cols = dict(t0=t, theta=hist.theta_rad, acx=hist.a_x_m_s2, acy=hist.a_y_m_s2,
                alph=hist.alpha_rad_s2)
    lines = []
    for var, name in HISTORY_FILES:
        if name == "on":
            values = [1.0, 1.0] if on else [0.0, 1.0]
        elif name.endswith("_rate"):
            c = cols[name[:-5]]
            values = [(c[k + 1] - c[k]) / (t[k + 1] - t[k]) for k in range(k0, k1)]
        else:
            values = cols[name][k0:k1]
        path = f"{seg_dir}/motion/{name}.txt"
        # one line more than is read, so that no file runs out (an exhausted file-style
        # variable is deleted, the case the comment on HISTORY_FILES warns of)
        files[path] = "".join(f"{float(v)!r}\n" for v in list(values) + [values[-1]])
        lines.append(f"variable {var} file {path}")
    return lines


def _interval_loop(n: int, every: int, nexts: str, label: str) -> list[str]:
    """n runs of one interval each, the history's files advanced after each."""
    return [f"variable {label}n loop {n}",
            f"label           {label}",
            f"run             {every} pre no post no",
            nexts,
            f"next            {label}n",
            f"jump            SELF {label}"]


def render_input(cfg: DemConfig, seg_dir: str, restart_file: str | None,
                 feed_mass_kg: float, start_step: int = 0, files: dict | None = None) -> str:
    """The input of a segment from start_step; the files it reads (a history's) go into
    ``files`` ({path relative to the run folder: text}) when it is given."""
    lay = outlet_layout(cfg)
    box = lay["box"]
    classes = cfg.size_classes
    kept = cfg.kept_mass_fraction
    templates = []
    pairs = []
    for k, c in enumerate(classes, start=1):
        if k > 1:
            templates.append(f"fix pts{k} all particletemplate/sphere {_PRIMES[k]} atom_type 1 "
                             f"density constant {cfg.density_kg_m3:.9g} radius constant "
                             f"{0.5 * c.diameter_m:.9g}")
        pairs.append(f"pts{k} {c.mass_fraction / kept:.9f}")
    # the weights must sum to 1 exactly in LIGGGHTS' check; put the rounding on the last
    weights = [round(c.mass_fraction / kept, 9) for c in classes]
    weights[-1] = round(1.0 - sum(weights[:-1]), 9)
    pairs = [f"pts{k} {wk:.9f}" for k, wk in enumerate(weights, start=1)]
    max_d = max(c.diameter_m for c in classes)
    runs, feeding, extra = run_commands(cfg, start_step, seg_dir)
    if files is not None:
        files.update(extra)
    header = _HEADER.substitute(
        config_path=cfg.source_path, name=cfg.name,
        preamble=granular_preamble("f f p" if cfg.side_boundaries == "periodic" else "f f f"))
    if cfg.processors is not None:
        header += "processors      {} {} {}\n".format(*cfg.processors)
    if restart_file is None:
        start = _CREATE.substitute(**{k: f"{v:.9g}" for k, v in box.items()})
    else:
        start = _RESTART.substitute(restart_file=restart_file)
    dump_every = max(1, int(round(cfg.dump_interval_s / cfg.dt_s)))
    restart_every = max(1, int(round(cfg.restart_interval_s / cfg.dt_s)))
    body = _BODY.substitute(
        skin=f"{cfg.neighbor_skin_m:.9g}",
        binsize=(f" binsize {cfg.neighbor_bin_size_m:.9g}" if cfg.neighbor_bin_size_m else ""),
        materials=materials_block(cfg, cfg.dt_s),
        g=f"{cfg.gravity_m_s2:.9g}",
        meshes=screen_mesh_commands(cfg),
        lower_columns=("f_lower[1] f_lower[2] f_lower[6]" if "lower" in cfg.decks
                       else "v_nolower v_nolower v_nolower"),
        movers=moving_mesh_commands(cfg) if cfg.motion_frame == "moving_mesh" else "",
        gravity=(f"fix gravi all gravity {cfg.gravity_m_s2:.9g} vector 0.0 -1.0 0.0"
                 if cfg.motion_frame == "moving_mesh" else deck_frame_commands(cfg)),
        seg_dir=seg_dir, rho=f"{cfg.density_kg_m3:.9g}", r1=f"{0.5 * classes[0].diameter_m:.9g}",
        templates="\n".join(templates), seed_dist=_PRIMES[-1],
        n_classes=len(classes), dist_pairs=" ".join(pairs),
        insertion=(INSERTION.format(seed=cfg.seed, mass=f"{feed_mass_kg:.9g}",
                                    rate=f"{cfg.mass_flow_kg_s:.9g}",
                                    vy=repr(-float(cfg.feed_inlet_speed_m_s)),
                                    extrude=f"{max(0.15, 2.0 * max_d):.9g}")
                   if feeding else "# the feed has stopped (feed stop_s): no insertion"),
        runs=runs,
        xd=f"{cfg.upper.discharge_x_m:.9g}", yl0=f"{cfg.lower.y_feed_m:.9g}",
        yu0=f"{cfg.upper.y_feed_m:.9g}", tan_b=f"{math.tan(cfg.slope_rad):.12g}",
        below=f"{cfg.deck_thickness_m / math.cos(cfg.slope_rad) + 0.005:.9g}",
        band=f"{cfg.band_above_upper_m:.9g}", nout=cfg.force_output_every_steps,
        dump_every=dump_every, dump_columns=DUMP_COLUMNS, restart_every=restart_every,
        thermo=cfg.thermo_every_steps)
    return header + start + body


# primes > 10000 for LIGGGHTS' random seeds (it insists on primes)
_PRIMES = [15485867, 32452843, 49979687, 67867967, 86028121, 104395301, 122949823, 141650939,
           160481183, 179424673]


CONVERT_DIR = "convert"
# the particles' columns of every dump (vibscreen.dem.run_folder.read_dump reads them by name)
DUMP_COLUMNS = "id type x y z vx vy vz radius mass"


def render_step_conversion(cfg: DemConfig, run_dir: Path, restart_file: str, step: int,
                           converted: str) -> Path:
    """The input that rewrites a restart of a coarser time step as one of cfg's at ``step``
    (the checkpoint's time over cfg's step), with every fix the run defines, so that their
    states go into the new restart. LIGGGHTS 3.8 takes reset_timestep after a restart only
    right before a run, and fix ave/time set its next output step when defined: the
    outputs are dropped for the one 0-step run that writes the restart."""
    return _zero_step_input(cfg, run_dir, restart_file, step,
                            f"reset_timestep  {int(step)}\nrun             0\n"
                            f"write_restart   {converted}\n")


def render_snapshot(cfg: DemConfig, run_dir: Path, restart_file: str, step: int,
                    dump_file: str) -> Path:
    """The input that writes the particles of a restart (written at ``step``) as one dump,
    with the columns of the run's own dumps, by a 0-step run with every fix the run
    defines."""
    return _zero_step_input(cfg, run_dir, restart_file, step,
                            f"dump            snap all custom 1 {dump_file} {DUMP_COLUMNS}\n"
                            "run             0\n")


def _zero_step_input(cfg: DemConfig, run_dir: Path, restart_file: str, step: int,
                     tail: str) -> Path:
    """convert/in.convert: the run's input from a restart up to its run command, its
    outputs dropped, then ``tail``."""
    write_meshes(cfg, run_dir / "meshes")
    (run_dir / CONVERT_DIR).mkdir(parents=True, exist_ok=True)
    files = {}
    text = render_input(cfg, CONVERT_DIR, restart_file, 1.0, int(step), files)
    for rel, content in files.items():
        (run_dir / rel).parent.mkdir(parents=True, exist_ok=True)
        write_text_atomically(run_dir / rel, content)
    # a restart at the configuration's end has no run command left to cut at
    cut = text.find("\nrun ")
    head = text if cut < 0 else text[:cut + 1]
    head += "unfix           forces\nunfix           masses\nundump          parts\n" + tail
    path = run_dir / CONVERT_DIR / "in.convert"
    write_text_atomically(path, head)
    return path


def render_run(cfg: DemConfig, run_dir: Path, segment: int, restart_file: str | None,
               start_time_s: float, origin: dict | None = None) -> tuple[Path, str]:
    """Write meshes (first segment) and the input of one segment; return (path, sha256).

    start_time_s is where the segment begins (for the record). ``origin`` describes a run
    that starts from another run's checkpoint instead of empty decks: the checkpoint's
    time and the feed mass LIGGGHTS had inserted by then (``feed_inserted_kg``).
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "restart").mkdir(exist_ok=True)
    seg_dir = f"seg{segment:02d}"
    (run_dir / seg_dir).mkdir(exist_ok=True)
    counts = write_meshes(cfg, run_dir / "meshes")
    # LIGGGHTS keeps counting the inserted mass across a restart, so the limit is the feed
    # of the whole configured run (plus a second's margin), never of the remaining part:
    # a limit for the remaining time alone stopped the feed of a resumed run early. A run
    # from a checkpoint carries the mass inserted before it.
    if origin is None:
        feed_mass = cfg.mass_flow_kg_s * (cfg.simulated_time_s + 1.0)
    else:
        feed_mass = origin["feed_inserted_kg"] + cfg.mass_flow_kg_s * (
            cfg.simulated_time_s - origin["time_s"] + 1.0)
    files = {}
    text = render_input(cfg, seg_dir, restart_file, feed_mass,
                        int(round(start_time_s / cfg.dt_s)), files)
    for rel, content in files.items():
        (run_dir / rel).parent.mkdir(parents=True, exist_ok=True)
        write_text_atomically(run_dir / rel, content)
    name = "in.liggghts" if restart_file is None else f"in.resume.{segment:02d}"
    path = run_dir / name
    write_text_atomically(path, text)
    digest = hashlib.sha256(text.encode()).hexdigest()
    info = dict(
        run_info_version=RUN_INFO_VERSION, config=cfg.name, config_path=cfg.source_path,
        dt_s=cfg.dt_s, steps_per_period=cfg.steps_per_period, frequency_hz=cfg.frequency_hz,
        force_output_every_steps=cfg.force_output_every_steps, total_steps=cfg.total_steps,
        restart_every_steps=max(1, int(round(cfg.restart_interval_s / cfg.dt_s))),
        dump_every_steps=max(1, int(round(cfg.dump_interval_s / cfg.dt_s))),
        mesh_triangles=counts, layout=outlet_layout(cfg), last_segment=segment,
        last_segment_start_s=start_time_s,
        upper_open_area=cfg.upper.pattern.open_area_fraction,
        lower_open_area=cfg.lower.pattern.open_area_fraction,
        upper_slots=[cfg.upper.pattern.rows_along_flow, cfg.upper.pattern.columns_across],
        lower_slots=[cfg.lower.pattern.rows_along_flow, cfg.lower.pattern.columns_across],
        feed_mass_limit_kg=feed_mass,
        feed_stop_s=cfg.feed_stop_s,
        motion_history=(None if cfg.motion_history is None else dict(
            path=cfg.motion_history.path, sha256=cfg.motion_history.sha256,
            start_s=cfg.motion_history.start_s, end_s=cfg.motion_history.end_s)),
    )
    if origin is not None:
        info["origin"] = origin
    write_text_atomically(run_dir / "run_info.json", json.dumps(info, indent=2))
    return path, digest
