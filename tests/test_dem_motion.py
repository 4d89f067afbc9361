"""Deck motion from a model run: the Fourier series the two-way DEM runs are driven with."""
import math

import numpy as np
import pytest

from vibscreen.dem.config import MotionHarmonic
from vibscreen.dem.motion import evaluate, fourier_motion, model_to_dem, motion_toml, orbit_residual

F_HZ = 15.75


def _samples(harmonics, n_periods=20, per_period=64, t0=3.0):
    t = t0 + np.arange(n_periods * per_period + 1) / (per_period * F_HZ)
    return t, evaluate(harmonics, F_HZ, t)


def test_series_is_recovered_from_its_samples():
    want = (MotionHarmonic(1, 3.7866e-3, math.radians(92.0), 3.25e-3, math.radians(90.0),
                           0.744e-4, math.radians(89.1)),
            MotionHarmonic(2, 2e-4, -0.5, 4e-4, 2.0, 1e-5, 1.0),
            MotionHarmonic(3, 0.0, 0.0, 5e-5, -1.0, 0.0, 0.0),
            MotionHarmonic(4, 1e-5, 0.3, 0.0, 0.0, 2e-6, -2.0))
    t, q = _samples(want)
    got = fourier_motion(t, q + np.array([1e-3, -4e-3, 2e-5]), F_HZ)   # static offset ignored
    for g, w in zip(got, want):
        assert g.order == w.order
        for name in ("x", "y", "theta"):
            ga, wa = getattr(g, f"{name}_amplitude_{'rad' if name == 'theta' else 'm'}"), \
                getattr(w, f"{name}_amplitude_{'rad' if name == 'theta' else 'm'}")
            assert ga == pytest.approx(wa, abs=1e-12 * 4e-3 / (1 if name != "theta" else 50))
            if wa > 0:
                gp, wp = getattr(g, f"{name}_phase_rad"), getattr(w, f"{name}_phase_rad")
                assert math.remainder(gp - wp, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert np.max(orbit_residual(got, F_HZ, t, q)) < 1e-12


def test_truncation_is_what_the_residual_reports():
    """A 5X component the series leaves out is the residual (its share of peak-to-peak)."""
    base = (MotionHarmonic(1, 3e-3, 0.0, 3e-3, 0.2, 1e-4, 0.4),)
    extra = (MotionHarmonic(5, 6e-5, 0.0, 0.0, 0.0, 0.0, 0.0),)
    t, q = _samples(base + extra)
    got = fourier_motion(t, q, F_HZ)
    res = orbit_residual(got, F_HZ, t, q)
    assert res[0] == pytest.approx(6e-5 / np.ptp(q[:, 0]), rel=1e-6)
    assert res[1] < 1e-12 and res[2] < 1e-12


def test_model_frame_is_mirrored():
    q = np.array([[1.0, 2.0, 0.1]])
    assert model_to_dem(q).tolist() == [[-1.0, 2.0, -0.1]]


def test_toml_round_trip(tmp_path):
    from pathlib import Path
    from vibscreen.dem.config import load_config
    hs = (MotionHarmonic(1, 3.7866e-3, 1.6, 3.25e-3, 1.57, 0.744e-4, 1.55),
          MotionHarmonic(2, 2e-4, -0.5, 4e-4, 2.0, 1e-5, 1.0))
    configs = Path(__file__).resolve().parents[1] / "dem_tables" / "configs"
    text = (configs / "production.toml").read_text()
    head, rest = text.split("[motion]")
    tail = rest[rest.index("[scale]"):]
    path = tmp_path / "m.toml"
    # the source the first two-way iteration wrote: an apostrophe once broke the TOML
    source = "the model's settled motion on \"production\" (C:\\runs)"
    path.write_text(head + motion_toml(hs, frequency_hz=F_HZ, cm_x_m=4.942, cm_y_m=1.463,
                                       source=source) + "\n" + tail)
    cfg = load_config(path)
    assert cfg.motion_source == source
    for g, w in zip(cfg.motion_harmonics, hs):
        assert g.x_amplitude_m == pytest.approx(w.x_amplitude_m, rel=1e-8)
        assert g.theta_phase_rad == pytest.approx(w.theta_phase_rad, rel=1e-8)


def test_relaxation_moves_part_of_the_way_on_complex_amplitudes():
    from vibscreen.dem.twoway import relax
    a = (MotionHarmonic(1, 1e-3, 0.0, 2e-3, 0.0, 1e-4, 0.0),)
    b = (MotionHarmonic(1, 1e-3, math.pi / 2, 4e-3, 0.0, 1e-4, math.pi),)
    half = relax(a, b, 0.5)[0]
    assert half.x_amplitude_m == pytest.approx(1e-3 * math.sqrt(0.5), rel=1e-12)
    assert half.x_phase_rad == pytest.approx(math.pi / 4, rel=1e-12)
    assert half.y_amplitude_m == pytest.approx(3e-3, rel=1e-12)
    assert half.theta_amplitude_rad == pytest.approx(0.0, abs=1e-18)
    assert relax(a, b, 1.0)[0].y_amplitude_m == pytest.approx(4e-3, rel=1e-12)


def test_twoway_configuration_is_the_base_with_the_new_motion(tmp_path):
    from pathlib import Path
    from vibscreen.dem.config import load_config
    from vibscreen.dem.twoway import _config_text
    configs = Path(__file__).resolve().parents[1] / "dem_tables" / "configs"
    base = load_config(configs / "production.toml")
    hs = (MotionHarmonic(1, 4.2e-3, 1.59, 3.65e-3, 1.70, 2.0e-4, -1.45),
          MotionHarmonic(2, 9e-6, 0.34, 3.3e-5, -0.16, 1.8e-6, 2.9))
    ck = tmp_path / "ck"
    ck.mkdir()
    (ck / "checkpoint.json").write_text("{}")
    text = _config_text((configs / "production.toml").read_text(), hs, name="twoway_k01",
                        end_s=140.0, checkpoint_rel="ck", cfg=base, source="test")
    path = tmp_path / "twoway_k01.toml"
    path.write_text(text)
    cfg = load_config(path)
    assert cfg.name == "twoway_k01" and cfg.simulated_time_s == 140.0
    assert cfg.start_checkpoint == str(ck.resolve())
    assert [h.order for h in cfg.motion_harmonics] == [1, 2]
    assert cfg.motion_harmonics[0].theta_phase_rad == pytest.approx(-1.45, rel=1e-9)
    # everything else is the base's
    for name in ("size_classes", "dt_s", "youngs_wall_pa", "mass_flow_kg_s", "dem_scale", "upper"):
        assert getattr(cfg, name) == getattr(base, name)


def test_toml_string_round_trips_what_a_source_or_path_may_hold():
    import tomllib
    from vibscreen.files import toml_string
    for text in ("the model's \"motion\"", "C:\\runs\\k01", "tab\tnewline\n", "DEL\x7f",
                 "beyond the BMP \U0001F600", ""):
        assert tomllib.loads("s = " + toml_string(text))["s"] == text


def _converged_layout(tmp_path):
    import shutil
    from pathlib import Path
    tables = tmp_path / "dem_tables"
    here = tables / "twoway"
    here.mkdir(parents=True)
    shutil.copytree(Path(__file__).resolve().parents[1] / "dem_tables" / "smoke", here / "twoway_k02")
    history = [dict(iteration=0, table="../production", model=dict(response=dict(stroke_A_m=0.0104))),
               dict(iteration=1, table="twoway_k01"), dict(iteration=2, table="twoway_k02")]
    plan = dict(tolerance=dict(stroke_rel=0.005, direction_deg=0.2, theta_rel=0.01),
                adapt_s=25.0, window_s=8.0, settle_s=30.0)
    return tables, here, history, plan


def test_converged_table_is_shipped_with_its_history(tmp_path):
    """The last iteration's table moves to dem_tables/ under the plan's name, loadable by
    that name, with the iteration in its metadata and the history pointing there; shipping
    another run to the same name is refused."""
    import json
    from vibscreen.dem.twoway import ship_converged
    from vibscreen.dem_catalogue import available_tables, load_table
    tables, here, history, plan = _converged_layout(tmp_path)
    ship_converged(here, history, tables / "production_twoway", plan, here / "history.json")
    assert not (here / "twoway_k02").exists()
    assert history[-1]["table"] == "../production_twoway"
    assert json.loads((here / "history.json").read_text()) == history
    table = load_table("production_twoway", tables)
    tw = table.metadata["twoway"]
    assert table.metadata["name"] == "production_twoway"
    assert tw["converged_after_iterations"] == 2 and tw["run"] == "twoway_k02"
    assert [row["table"] for row in tw["history"]] == ["production", "twoway_k01", "twoway_k02"]
    assert json.loads(json.dumps(tw)) == tw
    assert available_tables(tables) == ["production_twoway"]
    (here / "twoway_k03").mkdir()
    history.append(dict(iteration=3, table="twoway_k03"))
    with pytest.raises(FileExistsError, match="holds run 'twoway_k02', not 'twoway_k03'"):
        ship_converged(here, history, tables / "production_twoway", plan, here / "history.json")


def test_an_interrupted_ship_is_finished_by_running_it_again(tmp_path):
    """Interrupted after the table was moved but before the history was rewritten: the
    history still names the iteration's table, whose copy is still there."""
    import shutil
    from vibscreen.dem.twoway import ship_converged
    tables, here, history, plan = _converged_layout(tmp_path)
    ship_converged(here, [dict(r) for r in history], tables / "production_twoway", plan,
                   tmp_path / "elsewhere.json")
    shutil.copytree(tables / "production_twoway", here / "twoway_k02")    # as before the rmtree
    ship_converged(here, history, tables / "production_twoway", plan, here / "history.json")
    assert history[-1]["table"] == "../production_twoway"
    assert not (here / "twoway_k02").exists()


def test_a_failed_ship_leaves_no_partial_table(tmp_path):
    from vibscreen.dem.twoway import ship_converged
    from vibscreen.dem_catalogue import available_tables
    tables, here, history, plan = _converged_layout(tmp_path)
    (here / "twoway_k02" / "metadata.json").unlink()
    with pytest.raises(FileNotFoundError):
        ship_converged(here, history, tables / "production_twoway", plan, here / "history.json")
    assert not (tables / "production_twoway").exists()
    assert [p.name for p in tables.iterdir()] == ["twoway"]        # no .tmp_ folder left
    assert (here / "twoway_k02" / "forces.csv").is_file()           # the source untouched
    assert history[-1]["table"] == "twoway_k02" and not (here / "history.json").exists()
    assert available_tables(tables) == []
