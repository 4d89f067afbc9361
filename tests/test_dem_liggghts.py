"""End-to-end tests that run LIGGGHTS (skipped, with the reason, when it is not installed).

- a single particle resting on a deck and pushed against a wall: the x mirror, the 12x
  scale and the moment's reference point, checked by hand through the real output path
  (fix mesh/surface/stress -> fix ave/time -> read_run -> write_table -> replay);
- the smoke configuration through the runner (interrupted and resumed), post-processing
  and the table loader.
"""
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from vibscreen.dem import geometry as g
from vibscreen.dem.input_deck import CONTACT_MODEL, GRANULAR_PREAMBLE, MATERIALS, materials_block
from vibscreen.dem.postprocess import make_table
from vibscreen.dem.run_folder import RunError, read_run
from vibscreen.dem.runner import run
from vibscreen.dem_catalogue import load_table
from vibscreen.dem_table import DemForceTable, write_table

REPO = Path(__file__).resolve().parents[1]
needs_liggghts = pytest.mark.skipif(shutil.which("liggghts") is None,
                                    reason="LIGGGHTS is not on PATH (apt-get install -y "
                                           "--no-install-recommends liggghts); CI installs it")

# Table 1's stiffness and restitution, no friction (the particle must slide to the wall).
SINGLE = GRANULAR_PREAMBLE + """\
region d block -0.1 1.0 0.5 1.5 0.0 0.305 units box
create_box 2 d
neighbor 0.004 bin
neigh_modify delay 0
""" + MATERIALS.substitute(E_p=2.3e7, E_w=5e5, nu=0.3, e_pp=0.1, e_pw=0.2, mu_pp=0.0, mu_pw=0.0,
                           mur=0.0, dt=2e-5, contact=CONTACT_MODEL) + """\
fix gravi all gravity 9.81 vector 0.0 -1.0 0.0
fix upper all mesh/surface/stress file upper.stl type 2 reference_point {cx} {cy} 0.0
fix lower all mesh/surface/stress file lower.stl type 2 reference_point {cx} {cy} 0.0
fix walls all mesh/surface/stress file walls.stl type 2 reference_point {cx} {cy} 0.0
fix screen all wall/gran model hertz tangential history rolling_friction cdt mesh n_meshes 3 meshes upper lower walls
create_atoms 1 single {x0} {y0} 0.15 units box
set atom 1 diameter {d} density 2700
fix push all addforce {push} 0.0 0.0
fix integr all nve/sphere
fix forces all ave/time 1 10 10 f_upper[1] f_upper[2] f_upper[6] f_lower[1] f_lower[2] f_lower[6] f_walls[1] f_walls[2] f_walls[6] f_upper[7] f_upper[8] file seg00/forces.txt
variable m equal mass[1]
variable n equal atoms
fix masses all ave/time 10 1 10 v_m v_n file seg00/mass.txt
variable px equal x[1]
variable py equal y[1]
fix pos all ave/time 10 1 10 v_px v_py file seg00/position.txt
run 40000
"""


@needs_liggghts
def test_single_particle_mirror_scale_and_moment_reference(tmp_path):
    cx, cy = 4.942, 1.463          # the empty screen's cm, DEM frame
    d, rho, push = 0.045, 2700.0, 0.5
    mass = rho * math.pi / 6 * d ** 3
    y_deck, x_wall = 1.0, 0.6
    w = 0.305
    # a horizontal deck at y = 1, a wall at x = 0.6 facing -x, a far-away third mesh
    g.write_ascii_stl(str(tmp_path / "upper.stl"), "upper", g.rectangle_triangles(
        (0.0, y_deck, 0.0), (0.0, y_deck, w), (0.9, y_deck, w), (0.9, y_deck, 0.0)))
    g.write_ascii_stl(str(tmp_path / "walls.stl"), "walls", g.rectangle_triangles(
        (x_wall, 0.9, 0.0), (x_wall, 0.9, w), (x_wall, 1.4, w), (x_wall, 1.4, 0.0)))
    g.write_ascii_stl(str(tmp_path / "lower.stl"), "lower", g.rectangle_triangles(
        (0.0, 0.6, 0.0), (0.0, 0.6, w), (0.2, 0.6, w), (0.2, 0.6, 0.0)))
    (tmp_path / "seg00").mkdir()
    (tmp_path / "in.single").write_text(SINGLE.format(cx=cx, cy=cy, x0=x_wall - d / 2 - 5e-4,
                                                      y0=y_deck + d / 2 + 5e-4, d=d,
                                                      push=push))
    (tmp_path / "run_info.json").write_text(json.dumps(dict(dt_s=2e-5,
                                                            force_output_every_steps=10)))
    out = subprocess.run(["liggghts", "-in", "in.single"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stdout[-2000:]
    data = read_run(tmp_path)
    pos = np.loadtxt(tmp_path / "seg00" / "position.txt")
    last = slice(-200, None)                       # the particle is at rest by then
    xp, yp = pos[last, 1].mean(), pos[last, 2].mean()
    fx, fy, mz = (data.fx_dem_n[last].mean(), data.fy_dem_n[last].mean(),
                  data.mz_dem_nm[last].mean())
    mg = mass * 9.81
    # DEM frame, by hand: the particle pushes the wall with +P and the deck with -mg;
    # frictionless, so the deck's force acts at x_p and the wall's at y_p
    assert fx == pytest.approx(push, rel=1e-3)
    assert fy == pytest.approx(-mg, rel=1e-3)
    mz_hand = (xp - cx) * (-mg) - (yp - cy) * push
    assert mz == pytest.approx(mz_hand, rel=1e-3)
    # the table turns that into the model frame, full machine
    h = 1.0 / 15.75 / 4
    n = 4
    meta = dict(dem_scale=12.0, loop=dict(n_periods=1),
                excitation=dict(frequency_hz=15.75, exciter_angle_at_t0_rad=0.0))
    table = load_table(write_table(tmp_path / "table", [(k + 0.5) * h for k in range(n)],
                                   [fx] * n, [fy] * n, [mz] * n, [mass] * n, meta))
    Fx, Fy, M = table.force_at(0.01)
    assert Fx == pytest.approx(-12.0 * push, rel=1e-3)        # x mirrored: toward support B
    assert Fy == pytest.approx(-12.0 * mg, rel=1e-3)
    # in the model frame the particle sits (cx - xp) ahead of the cm toward B and the
    # weight pulls it down: a clockwise-negative moment -(cx - xp) 12 mg ... plus the push
    x_model, y_model = -(xp - cx), yp - cy
    assert M == pytest.approx(x_model * Fy - y_model * Fx, rel=1e-3)
    assert M == pytest.approx(-12.0 * mz_hand, rel=1e-3)


def _wait_for(predicate, timeout_s):
    t0 = time.time()
    while time.time() - t0 < timeout_s:
        if predicate():
            return True
        time.sleep(0.2)
    return False


@needs_liggghts
def test_smoke_run_interrupt_resume_postprocess_and_load(tmp_path):
    cfg = REPO / "dem_tables" / "configs" / "smoke.toml"
    run_dir = tmp_path / "smoke"
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO / "fmu_src") + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.Popen([sys.executable, "-m", "vibscreen.dem.run", str(cfg), str(run_dir)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    # interrupt once the second restart file exists (1.0 s simulated)
    ok = _wait_for(lambda: (run_dir / "restart" / "b.restart").exists(), 90)
    os.killpg(proc.pid, signal.SIGTERM)
    proc.wait(timeout=30)
    assert ok, "no restart file within 90 s"
    assert not (run_dir / "DONE.json").exists()
    run(cfg, run_dir, echo=lambda s: None)               # resumes from the restart file
    segs = sorted(p.name for p in run_dir.glob("seg[0-9][0-9]"))
    assert segs == ["seg00", "seg01"]
    start = json.loads((run_dir / "seg01" / "segment.json").read_text())["start_step"]
    assert start > 0
    with pytest.raises(RunError, match="refusing to overwrite"):
        run(cfg, run_dir, echo=lambda s: None)
    data = read_run(run_dir)                              # continuous across the resume
    assert np.all(np.diff(data.step) == data.nout)
    assert data.step[-1] >= 60000
    meta = make_table(run_dir, tmp_path / "smoke_table", require_steady=False)
    table = load_table(tmp_path / "smoke_table")
    assert isinstance(table, DemForceTable)
    assert table.n_periods == meta["loop"]["n_periods"] >= 16
    fx, fy, m = table.force_at(1.234)
    assert all(math.isfinite(v) for v in (fx, fy, m))
    assert table.mean_force()[1] < 0.0                   # the ore pushes the screen down
    assert meta["case1_ore"]["n_dumps"] >= 1 and meta["case1_ore"]["M_ore_kg"] > 0
    left = sum(c["left_over_upper"] + c["left_over_lower"] + c["passed_lower"]
               for c in meta["partition"]["classes"])
    assert left > 0
    # the ledger across the resume: every particle once, the insertions the log reports
    ledger = meta["partition"]["mass_balance"]
    assert ledger["particles_lost"] == 0 and ledger["particles_counted_twice"] == 0
    assert ledger["particles_fed"] == ledger["particles_inserted_by_log"] > 0
    for c in ledger["classes"]:
        assert c["in_box_start"] + c["fed_counted"] == (
            c["in_box_end"] + c["left_over_upper"] + c["left_over_lower"] + c["passed_lower"])
    assert (tmp_path / "smoke_table" / "force_history_spectrum.png").stat().st_size > 10000
    # the run's records kept beside the table (the ledger's source), with their digests,
    # and the meshes' digests
    import gzip
    import hashlib
    records = meta["run"]["records"]
    assert any(k.endswith("out_lower.txt") for k in records) and any(
        k.startswith("seg01/") for k in records)
    for rel, digest in records.items():
        kept = tmp_path / "smoke_table" / "records" / (rel + ".gz")
        assert hashlib.sha256(gzip.decompress(kept.read_bytes())).hexdigest() == digest
    assert set(meta["run"]["mesh_sha256"]) >= {"upper.stl", "lower.stl", "walls.stl"}
    assert meta["run"]["mesh_sha256"]["upper.stl"] == hashlib.sha256(
        (run_dir / "meshes" / "upper.stl").read_bytes()).hexdigest()


FRAME_TEST = GRANULAR_PREAMBLE + """\
region d block -0.5 1.5 0.5 1.5 0 0.305 units box
create_box 2 d
neighbor 0.004 bin
neigh_modify delay 0
{materials}
{gravity}
fix upper all mesh/surface/stress file upper.stl type 2 reference_point {cx} {cy} 0.0
fix lower all mesh/surface/stress file lower.stl type 2 reference_point {cx} {cy} 0.0
fix walls all mesh/surface/stress file walls.stl type 2 reference_point {cx} {cy} 0.0
fix screen all wall/gran model hertz tangential history rolling_friction cdt mesh n_meshes 3 meshes upper lower walls
{movers}
create_atoms 1 single 0.5 1.0224 0.15 units box
set atom 1 diameter 0.045 density 2700
fix integr all nve/sphere
fix f all ave/time 1 10 10 f_upper[1] f_upper[2] f_upper[6] file forces.txt
run {steps}
"""


@needs_liggghts
def test_deck_frame_equals_moving_meshes_for_a_resting_particle(tmp_path):
    """The production runs the decks at rest with the frame's inertial forces instead of
    moving 38 000 triangles; for a particle that stays in contact the two must give the
    same force and moment on the deck (motion scaled down so that it never lifts off)."""
    import dataclasses
    from vibscreen.dem.config import load_config
    from vibscreen.dem.input_deck import deck_frame_commands, moving_mesh_commands
    cfg = load_config(REPO / "dem_tables" / "configs" / "smoke.toml")
    cfg = dataclasses.replace(cfg, motion_harmonics=tuple(
        h.scaled(1 / 8, 1 / 8, 5 / 8) for h in cfg.motion_harmonics))
    g.write_ascii_stl(str(tmp_path / "upper.stl"), "upper", g.rectangle_triangles(
        (0.0, 1.0, 0.0), (0.0, 1.0, 0.3), (1.0, 1.0, 0.3), (1.0, 1.0, 0.0)))
    g.write_ascii_stl(str(tmp_path / "lower.stl"), "lower", g.rectangle_triangles(
        (0.0, 0.7, 0.0), (0.0, 0.7, 0.3), (0.2, 0.7, 0.3), (0.2, 0.7, 0.0)))
    g.write_ascii_stl(str(tmp_path / "walls.stl"), "walls", g.rectangle_triangles(
        (0.9, 1.1, 0.0), (0.9, 1.1, 0.3), (0.9, 1.3, 0.3), (0.9, 1.3, 0.0)))
    spp_out = cfg.steps_per_period // 10
    results = {}
    for mode in ("moving_mesh", "deck"):
        c = dataclasses.replace(cfg, motion_frame=mode)
        text = FRAME_TEST.format(
            materials=materials_block(c, c.dt_s), cx=c.cm_x_m, cy=c.cm_y_m, steps=20 * c.steps_per_period,
            gravity=("fix gravi all gravity 9.81 vector 0.0 -1.0 0.0" if mode == "moving_mesh"
                     else deck_frame_commands(c)),
            movers=moving_mesh_commands(c) if mode == "moving_mesh" else "")
        d = tmp_path / mode
        d.mkdir()
        (d / "in.frame").write_text(text)
        for name in ("upper", "lower", "walls"):
            shutil.copy(tmp_path / f"{name}.stl", d / f"{name}.stl")
        out = subprocess.run(["liggghts", "-in", "in.frame"], cwd=d, capture_output=True,
                             text=True, timeout=300)
        assert out.returncode == 0, out.stdout[-1500:]
        a = np.loadtxt(d / "forces.txt")[-10 * spp_out:]     # the last 10 periods
        res = {}
        for col, name in ((1, "fx"), (2, "fy"), (3, "mz")):
            k = np.fft.rfft(a[:, col] - a[:, col].mean())[10]
            res[name] = (a[:, col].mean(), 2 * abs(k) / len(a), np.angle(k))
        results[mode] = res
    mm, dk = results["moving_mesh"], results["deck"]
    mass = 2700 * math.pi / 6 * 0.045 ** 3
    assert dk["fy"][0] == pytest.approx(-mass * 9.81, rel=1e-3)
    for name in ("fx", "fy", "mz"):
        # the terms the deck frame leaves out are below 0.1 % of g; the resting contact
        # on a soft wall is a resonator, so allow 2 % on the 1X amplitude and 1 degree
        assert dk[name][1] == pytest.approx(mm[name][1], rel=0.02), name
        assert abs(dk[name][2] - mm[name][2]) < math.radians(1.0), name
    # and the vibration is really there: its 1X is a sizeable part of the weight
    assert mm["fy"][1] > 0.2 * mass * 9.81


@needs_liggghts
def test_a_history_drives_the_deck_frame_as_its_harmonic_motion_does(tmp_path):
    """The harmonic motion given as a history (samples every 10 steps, linear between
    them, a LIGGGHTS loop of one run per interval) loads a resting particle as the harmonic deck
    frame does: linear interpolation of a 1X acceleration at 128 samples a period is off
    by at most (pi / 128)^2 / 8 = 7.5e-5 of it, so the 1X of the force agrees to 1e-3."""
    import dataclasses
    from vibscreen.dem.config import load_config
    from vibscreen.dem.coastdown import _harmonic_accelerations
    from vibscreen.dem.input_deck import deck_frame_commands, run_commands
    from vibscreen.dem.motion_history import MotionHistory
    cfg = load_config(REPO / "dem_tables" / "configs" / "smoke.toml")
    periods = 20
    cfg = dataclasses.replace(cfg, simulated_time_s=periods * cfg.period_s,
                              motion_harmonics=tuple(h.scaled(1 / 8, 1 / 8, 5 / 8)
                                                     for h in cfg.motion_harmonics))
    n = cfg.total_steps // 10
    t = np.arange(n // 4, n + 1) * 10 * cfg.dt_s          # from period 5 on
    acc = _harmonic_accelerations(cfg, t)
    hist = MotionHistory("<test>", "", tuple(t), *(tuple(acc[:, j]) for j in range(4)),
                         tuple(np.full(t.size, cfg.frequency_hz)))
    for name, tri in (("upper", ((0.0, 1.0, 0.0), (0.0, 1.0, 0.3), (1.0, 1.0, 0.3), (1.0, 1.0, 0.0))),
                      ("lower", ((0.0, 0.7, 0.0), (0.0, 0.7, 0.3), (0.2, 0.7, 0.3), (0.2, 0.7, 0.0))),
                      ("walls", ((0.9, 1.1, 0.0), (0.9, 1.1, 0.3), (0.9, 1.3, 0.3), (0.9, 1.3, 0.0)))):
        g.write_ascii_stl(str(tmp_path / f"{name}.stl"), name, g.rectangle_triangles(*tri))
    spp_out = cfg.steps_per_period // 10
    results = {}
    for mode, c in (("harmonic", cfg), ("history", dataclasses.replace(cfg, motion_history=hist))):
        text = FRAME_TEST.format(materials=materials_block(c, c.dt_s), cx=c.cm_x_m, cy=c.cm_y_m,
                                 steps=c.total_steps, gravity=deck_frame_commands(c), movers="")
        runs, _, files = run_commands(c, 0, "seg00", has_feed=False)
        text = text.replace(f"run {c.total_steps}\n", runs)
        d = tmp_path / mode
        d.mkdir()
        (d / "in.frame").write_text(text)
        for rel, content in files.items():
            (d / rel).parent.mkdir(parents=True, exist_ok=True)
            (d / rel).write_text(content)
        for name in ("upper", "lower", "walls"):
            shutil.copy(tmp_path / f"{name}.stl", d / f"{name}.stl")
        out = subprocess.run(["liggghts", "-in", "in.frame"], cwd=d, capture_output=True,
                             text=True, timeout=600)
        assert out.returncode == 0, out.stdout[-1500:]
        a = np.loadtxt(d / "forces.txt")[-10 * spp_out:]     # the last 10 periods: history
        res = {}
        for col, name in ((1, "fx"), (2, "fy"), (3, "mz")):
            k = np.fft.rfft(a[:, col] - a[:, col].mean())[10]
            res[name] = (a[:, col].mean(), 2 * abs(k) / len(a), np.angle(k))
        results[mode] = res
    assert "loop" in text and text.count("\nrun ") < 10   # a loop, not a run per interval
    hm, hs = results["harmonic"], results["history"]
    for name in ("fx", "fy", "mz"):
        print(f"{name}: 1X {hm[name][1]:.6g} (harmonic) {hs[name][1]:.6g} (history), mean "
              f"{hm[name][0]:.6g} {hs[name][0]:.6g}")
        assert hs[name][1] == pytest.approx(hm[name][1], rel=1e-3), name
        assert abs(hs[name][2] - hm[name][2]) < 1e-3, name
        assert hs[name][0] == pytest.approx(hm[name][0], rel=1e-3, abs=1e-3 * hm["fy"][1])


@needs_liggghts
def test_a_checkpoint_at_a_coarser_step_continues_at_a_finer_one(tmp_path):
    """A run at half the time step from a checkpoint (the finer step a finer class needs,
    issue 27): the checkpoint's restart is rewritten at twice its step count (the step
    count is the DEM clock), the bed goes on where it was and the feed goes on."""
    from vibscreen.dem.checkpoint import read_checkpoint, write_checkpoint
    smoke = REPO / "dem_tables" / "configs" / "smoke.toml"
    (tmp_path / "coarse.toml").write_text(
        f'base = "{smoke}"\n[run]\nname = "smoke_coarse"\nsimulated_time_s = 0.6\n')
    run(tmp_path / "coarse.toml", tmp_path / "coarse", echo=lambda s: None)
    write_checkpoint(tmp_path / "coarse", tmp_path / "ck")
    ck = read_checkpoint(tmp_path / "ck")
    # the run's rate stays recomputable from the checkpoint: its segment's span and time
    (span,) = ck["run"]["segment_spans"]
    assert span["start_step"] == 0 and span["end_step"] >= ck["step"]
    assert span["wall_time_s"] == ck["run"]["wall_time_s"] > 0 and not span["wall_time_estimated"]
    # and over any stretch of it: the runner's clock at every thermo line, in order
    stamps, steps = np.array(span["progress"]).T[:2]
    assert len(steps) >= 2 and steps[-1] <= span["end_step"] and np.all(np.diff(steps) > 0)
    assert np.all(np.diff(stamps) >= 0) and stamps[-1] - stamps[0] <= span["wall_time_s"] + 1
    assert ck["run"]["earlier_folders"] == []             # a run from empty decks
    (tmp_path / "fine.toml").write_text(
        f'base = "{smoke}"\n[run]\nname = "smoke_fine"\nsteps_per_period = 2560\n'
        f'simulated_time_s = 0.8\n[start]\ncheckpoint = "ck"\n')
    said = []
    run(tmp_path / "fine.toml", tmp_path / "fine", echo=said.append)
    assert any(f"rewritten at step {2 * ck['step']}" in s for s in said)
    seg = json.loads((tmp_path / "fine" / "seg00" / "segment.json").read_text())
    assert seg["start_step"] == 2 * ck["step"]
    coarse, fine = read_run(tmp_path / "coarse"), read_run(tmp_path / "fine")
    assert fine.dt_s == pytest.approx(0.5 * coarse.dt_s, rel=1e-12)
    # the clock: the run's first samples within two output intervals of the checkpoint's
    # time, on the run's own step count
    assert 2 * ck["step"] < fine.step[0] <= 2 * ck["step"] + 2 * fine.nout
    assert 0.0 < fine.t_center_s[0] - ck["time_s"] < 2 * fine.nout * fine.dt_s
    assert np.all(np.diff(fine.step) == fine.nout) and fine.t_center_s[-1] < 0.8
    # the bed goes on where the checkpoint left it, and the feed keeps inserting: the
    # insertion's next batch, scheduled on the checkpoint's step count, comes at the start
    # (one batch: 21.8 particles, 0.15 s of this feed), then on the run's own schedule
    added = int(fine.n_particles[0]) - int(coarse.n_particles[-1])
    assert 0 <= added <= 25
    assert fine.n_particles[-1] > fine.n_particles[0]
    assert fine.ore_mass_kg[0] == pytest.approx(coarse.ore_mass_kg[-1], rel=0.05, abs=0.5)


@needs_liggghts
def test_a_checkpoints_bed_written_as_a_dump(tmp_path):
    """python -m vibscreen.dem.snapshot: a checkpoint's particles as one dump (the beds the
    fines' rule is applied to), every particle of it, the ore on the decks the run's own
    mass count; a configuration whose material is not the checkpoint's is refused."""
    from vibscreen.dem.checkpoint import CheckpointError, read_checkpoint, write_checkpoint
    from vibscreen.dem.config import load_config
    from vibscreen.dem.postprocess import ore_on_decks_mask
    from vibscreen.dem.run_folder import read_dump
    from vibscreen.dem.snapshot import snapshot_checkpoint
    smoke = REPO / "dem_tables" / "configs" / "smoke.toml"
    cfg_path = tmp_path / "short.toml"
    cfg_path.write_text(f'base = "{smoke}"\n[run]\nname = "smoke_short"\n'
                        'simulated_time_s = 0.6\n')
    run(cfg_path, tmp_path / "run", echo=lambda s: None)
    write_checkpoint(tmp_path / "run", tmp_path / "ck")
    ck = read_checkpoint(tmp_path / "ck")
    out = snapshot_checkpoint(tmp_path / "ck", tmp_path / "bed.txt", config_path=cfg_path)
    d = read_dump(out)
    assert d["x"].size == ck["particles"] > 0
    cfg = load_config(cfg_path)
    on = ore_on_decks_mask(d["x"], d["y"], cfg)
    # the run samples its ore mass with the same region, on the same step
    assert d["mass"][on].sum() == pytest.approx(ck["ore_on_decks_kg"], rel=1e-3, abs=1e-3)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".snapshot_")] == []
    cfg_path.write_text(cfg_path.read_text() + "[materials]\nfriction_pp = 0.31\n")
    with pytest.raises(CheckpointError, match=r"not the text .*: materials\.friction_pp changed"):
        snapshot_checkpoint(tmp_path / "ck", tmp_path / "again.txt", config_path=cfg_path)
    assert not (tmp_path / "again.txt").exists()
