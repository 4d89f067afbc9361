"""The DEM force table format: loader errors, frame conversion, phase alignment, looping."""
import csv
import json
import math
import shutil

import pytest

from vibscreen.dem_catalogue import available_tables, load_table
from vibscreen.dem_table import COLUMNS, DemForceTable, TableError, write_table

F_HZ = 15.75
SPP = 8  # samples per period in these synthetic tables


def _meta(angle=0.0, n_periods=2, scale=12.0):
    return dict(dem_scale=scale, loop=dict(n_periods=n_periods),
                excitation=dict(frequency_hz=F_HZ, exciter_angle_at_t0_rad=angle))


def _synthetic(tmp_path, name="t", angle=0.0, n_periods=2):
    """DEM-frame samples: Fx_dem = 1 + k, Fy_dem = -100 - k, Mz_dem = 10 k (k = sample)."""
    n = SPP * n_periods
    h = 1.0 / F_HZ / SPP
    t = [(k + 0.5) * h for k in range(n)]
    fx = [1.0 + k for k in range(n)]
    fy = [-100.0 - k for k in range(n)]
    mz = [10.0 * k for k in range(n)]
    m = [5.0] * n
    return write_table(tmp_path / name, t, fx, fy, mz, m, _meta(angle, n_periods)), h


def test_conversion_to_model_frame_and_scale(tmp_path):
    folder, h = _synthetic(tmp_path)
    table = load_table(folder)
    # at a sample centre the replay returns that sample exactly: Fx = -12 Fx_dem,
    # Fy = 12 Fy_dem, M = -12 Mz_dem
    for k in (0, 3, 11):
        fx, fy, m = table.force_at((k + 0.5) * h)
        assert fx == pytest.approx(-12.0 * (1.0 + k), abs=1e-9)
        assert fy == pytest.approx(12.0 * (-100.0 - k), abs=1e-9)
        assert m == pytest.approx(-12.0 * 10.0 * k, abs=1e-9)


def test_interpolation_is_linear_between_samples(tmp_path):
    folder, h = _synthetic(tmp_path)
    table = load_table(folder)
    fx, fy, m = table.force_at((2 + 0.5 + 0.25) * h)
    assert fx == pytest.approx(-12.0 * (1.0 + 2.25), abs=1e-9)
    assert m == pytest.approx(-12.0 * 22.5, abs=1e-9)


def test_loops_whole_periods(tmp_path):
    folder, h = _synthetic(tmp_path, n_periods=2)
    table = load_table(folder)
    period = 1.0 / F_HZ
    assert table.n_periods == 2
    assert table.period_total_s == pytest.approx(2 * period, rel=1e-12)
    for t in (0.001, 0.0123, 0.05):
        a = table.force_at(t)
        for shift in (2 * period, 6 * period, -2 * period):
            b = table.force_at(t + shift)
            assert b == pytest.approx(a, abs=1e-6)
    # across the wrap the replay interpolates from the last sample back to the first
    last, first = 2 * SPP - 1, 0
    fx_mid = table.force_at((last + 0.5 + 0.5) * h)[0]
    assert fx_mid == pytest.approx(-12.0 * 0.5 * ((1.0 + last) + (1.0 + first)), abs=1e-9)


def test_exciter_angle_shifts_the_time_axis(tmp_path):
    angle = 0.7  # rad: the exciter angle at the table's t = 0
    folder, h = _synthetic(tmp_path, angle=angle)
    table = load_table(folder)
    shift = angle / (2 * math.pi * F_HZ)
    # FMU time t has exciter angle Omega t; it matches table time t - angle/Omega
    assert table.force_at(shift + 3.5 * h) == pytest.approx((-12.0 * 4.0, 12.0 * -103.0,
                                                             -12.0 * 30.0), abs=1e-9)


def _copy(tmp_path, folder, name):
    dst = tmp_path / name
    shutil.copytree(folder, dst)
    return dst


def _rewrite_csv(path, edit):
    rows = list(csv.reader(open(path, newline="")))
    rows = edit(rows)
    with open(path, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)


def test_missing_column_is_named(tmp_path):
    folder, _ = _synthetic(tmp_path)
    bad = _copy(tmp_path, folder, "bad")
    _rewrite_csv(bad / "forces.csv", lambda rows: [r[:3] + r[4:] for r in rows])
    with pytest.raises(TableError, match=r"missing column\(s\) \['M_model_Nm'\]"):
        DemForceTable.from_folder(bad)


def test_non_monotonic_time_is_named(tmp_path):
    folder, _ = _synthetic(tmp_path)
    bad = _copy(tmp_path, folder, "bad")

    def swap(rows):
        rows[3][0], rows[4][0] = rows[4][0], rows[3][0]
        return rows
    _rewrite_csv(bad / "forces.csv", swap)
    with pytest.raises(TableError, match="time is not increasing at row 4"):
        DemForceTable.from_folder(bad)


def test_non_finite_value_is_named(tmp_path):
    folder, _ = _synthetic(tmp_path)
    bad = _copy(tmp_path, folder, "bad")

    def nan(rows):
        rows[5][2] = "nan"
        return rows
    _rewrite_csv(bad / "forces.csv", nan)
    with pytest.raises(TableError, match="line 6, column 'Fy_model_N': non-finite value"):
        DemForceTable.from_folder(bad)


@pytest.mark.parametrize("edit, message", [
    (lambda rows: rows[:7] + [rows[7][:-1]] + rows[8:], "line 8 has 7 fields; the header has 8"),
    (lambda rows: rows[:3] + [[rows[3][0], "12,5"] + rows[3][2:]] + rows[4:],
     "line 4, column 'Fx_model_N': '12,5' is not a number"),
    (lambda rows: rows[:2] + [[rows[2][0], "1.0e"] + rows[2][2:]] + rows[3:],
     "line 3, column 'Fx_model_N': '1.0e' is not a number"),
])
def test_malformed_rows_are_named(tmp_path, edit, message):
    """numpy parses a well-formed table in one call; anything else is read row by row, so
    the error still names the line and the column."""
    folder, _ = _synthetic(tmp_path)
    bad = _copy(tmp_path, folder, "bad")
    _rewrite_csv(bad / "forces.csv", edit)
    with pytest.raises(TableError, match=message):
        DemForceTable.from_folder(bad)


def test_unknown_version_and_wrong_units_are_named(tmp_path):
    folder, _ = _synthetic(tmp_path)
    bad = _copy(tmp_path, folder, "bad")
    meta = json.loads((bad / "metadata.json").read_text())
    meta["format_version"] = 99
    (bad / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(TableError, match=r"unknown format_version 99; this loader reads \[1\]"):
        DemForceTable.from_folder(bad)
    meta["format_version"] = 1
    meta["units"]["Fy_model_N"] = "kN"
    (bad / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(TableError, match="column 'Fy_model_N' is in 'kN'; expected 'N'"):
        DemForceTable.from_folder(bad)


def test_model_columns_must_match_dem_columns(tmp_path):
    folder, _ = _synthetic(tmp_path)
    bad = _copy(tmp_path, folder, "bad")

    def flip(rows):
        rows[2][1] = str(-float(rows[2][1]))  # Fx_model with the mirror forgotten
        return rows
    _rewrite_csv(bad / "forces.csv", flip)
    with pytest.raises(TableError, match="Fx_model_N .* is not -12.0 x Fx_dem_N"):
        DemForceTable.from_folder(bad)


def test_partial_periods_are_rejected(tmp_path):
    n = 13  # not a whole number of periods of 8 samples
    h = 1.0 / F_HZ / SPP
    with pytest.raises(TableError, match="spans 1.625000 excitation periods"):
        write_table(tmp_path / "p", [(k + 0.5) * h for k in range(n)], [0.0] * n, [-1.0] * n,
                    [0.0] * n, [1.0] * n, _meta(n_periods=2))
    assert not (tmp_path / "p").exists() and not (tmp_path / ".tmp_p").exists()


def test_unknown_name_lists_available_tables(tmp_path, monkeypatch):
    _synthetic(tmp_path, name="alpha")
    _synthetic(tmp_path, name="beta")
    monkeypatch.setenv("VIBSCREEN_DEM_TABLES", str(tmp_path))
    assert available_tables() == ["alpha", "beta"]
    with pytest.raises(TableError, match="one of the tables in .*: alpha, beta"):
        load_table("gamma")
    assert load_table("beta").n_periods == 2


def test_refuses_to_overwrite(tmp_path):
    folder, _ = _synthetic(tmp_path)
    with pytest.raises(TableError, match="refusing to overwrite"):
        _synthetic(tmp_path)


def test_columns_carry_units_in_their_names():
    for name, unit in COLUMNS.items():
        suffix = name.rsplit("_", 1)[1]
        assert suffix.replace("Nm", "N m") == unit or (suffix == "s" and unit == "s")


def test_case1_ore_from_metadata(tmp_path):
    n = 2 * SPP
    h = 1.0 / F_HZ / SPP
    meta = _meta()
    meta["case1_ore"] = dict(M_ore_kg=3000.0, I_ore_kg_m2=20000.0, a_ore_m=3.0, h_ore_m=-0.2)
    folder = write_table(tmp_path / "c1", [(k + 0.5) * h for k in range(n)], [0.0] * n,
                         [-1.0] * n, [0.0] * n, [1.0] * n, meta)
    ore = load_table(folder).case1_ore()
    assert (ore.M_ore, ore.I_ore, ore.a_ore, ore.h_ore) == (3000.0, 20000.0, 3.0, -0.2)


def test_a_table_gives_the_screen_it_was_made_for(tmp_path):
    """The screen record in the paper's names round-trips to the model's parameters; a table
    without one (written before tables recorded it) is the reference screen's; a record
    missing a key is named; the summary compares with Table 4 only on the reference screen."""
    import subprocess
    import sys
    from vibscreen.parameters import (paper_names_of_screen, reference_deck_geometry,
                                      reference_empty_screen)
    empty = reference_empty_screen(M=20000.0, a=2.3, b=3.0)
    deck = reference_deck_geometry()
    shipped = load_table("production")
    assert shipped.screen() == (reference_empty_screen(), deck)
    assert shipped.metadata["screen"]["name"] == "reference"
    folder, _ = _synthetic(tmp_path)
    assert load_table(folder).screen() == (reference_empty_screen(), deck)

    other = _copy(tmp_path, shipped.source, "other")
    meta = json.loads((other / "metadata.json").read_text())
    meta["screen"] = dict(name="other", **paper_names_of_screen(empty, deck))
    (other / "metadata.json").write_text(json.dumps(meta))
    assert load_table(other).screen() == (empty, deck)
    out = subprocess.run([sys.executable, "-m", "vibscreen.dem.summary", str(other)],
                         capture_output=True, text=True, check=True).stdout
    assert "Table 4" not in out and "M_ore 3322.8 kg, I_ore" in out
    assert "(Table 4: 3524.2)" in subprocess.run(
        [sys.executable, "-m", "vibscreen.dem.summary", shipped.source], capture_output=True,
        text=True, check=True).stdout

    del meta["screen"]["K_ay"]
    (other / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(TableError, match="metadata 'screen' has no 'K_ay'"):
        load_table(other).screen()


def test_a_family_outside_the_shipped_tables_is_given_by_path(tmp_path):
    """A folder with its own families.toml: by the folder (one family in it) or by
    <folder>/<family name>; the members are the folder's tables, not the shipped ones."""
    import shutil as sh
    from vibscreen.dem_catalogue import load_family, TableNotFound, tables_dir
    folder = tmp_path / "mine"
    folder.mkdir()
    for name in ("production_19mm_feed50", "production_19mm"):
        sh.copytree(tables_dir() / name, folder / name)
    (folder / "families.toml").write_text(
        '[mine]\ntables = ["production_19mm_feed50", "production_19mm"]\n')
    for given in (folder, folder / "mine"):
        fam = load_family(str(given), 12.0)
        assert [m.table.source for m in fam.members] == [
            str(folder / "production_19mm_feed50"), str(folder / "production_19mm")]
    (folder / "families.toml").write_text(
        '[a]\ntables = ["production_19mm"]\n[b]\ntables = ["production_19mm_feed50"]\n')
    with pytest.raises(TableNotFound, match=r"holds \['a', 'b'\]"):
        load_family(str(folder), 12.0)
    assert len(load_family(str(folder / "b"), 12.0).members) == 1


def test_the_binary_twin_gives_the_texts_columns_bitwise_and_only_for_its_own_text(tmp_path):
    """An FMU's tables carry their columns in binary (write_twin): loaded instead of the
    text, the same numbers to the bit; a twin of other bytes (the text edited since) and
    a damaged twin are not read, and a new twin replaces the old."""
    from vibscreen.dem_table import DATA_FILE, TWIN_FILE, write_twin
    src = load_table("production_19mm").source
    folder = tmp_path / "production_19mm"
    shutil.copytree(src, folder, ignore=shutil.ignore_patterns("inputs", "*.png"))
    text = DemForceTable.from_folder(folder)
    original = (folder / DATA_FILE).read_bytes()
    twin = write_twin(folder)
    assert twin.is_file() and twin.name.startswith("forces.") and twin.suffix == ".npy"
    binary = DemForceTable.from_folder(folder)
    for name in ("_fx", "_fy", "_m", "_dfx", "_dfy", "_dm"):
        assert getattr(binary, name) == getattr(text, name)
    # the twin is what is read: numbers put in it under this text's name come back. Its
    # name is the text's digest, so a text edited since finds no twin and is parsed.
    import numpy as np
    data = np.load(twin)
    data[:, 1:] *= 2.0
    np.save(twin, data)
    assert DemForceTable.from_folder(folder)._fx == [2.0 * x for x in text._fx]
    lines = (folder / DATA_FILE).read_text().splitlines()
    first = lines[1].split(",")
    first[-1] = repr(float(first[-1]) + 1e-3)          # the ore mass of one row
    (folder / DATA_FILE).write_text("\n".join(lines[:1] + [",".join(first)] + lines[2:]) + "\n")
    edited = DemForceTable.from_folder(folder)
    assert edited._fx == text._fx
    twin.write_bytes(b"not an npy file")
    new = write_twin(folder)
    assert new != twin and not twin.exists()
    assert sorted(p.name for p in folder.glob(TWIN_FILE.format(sha256="*"))) == [new.name]
    new.write_bytes(b"\x93NUMPY damaged")
    assert DemForceTable.from_folder(folder)._fx == text._fx
    # an FMU's folder: the metadata and the twin in place of the text, the same numbers
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    shutil.copy(folder / "metadata.json", shipped)
    (folder / DATA_FILE).write_bytes(original)
    alone = write_twin(folder, shipped)
    assert sorted(p.name for p in shipped.iterdir()) == sorted(["metadata.json", alone.name])
    assert alone.name == twin.name                    # named by the same text's digest
    from vibscreen.dem_table import has_data
    assert has_data(shipped) and available_tables(tmp_path) == ["production_19mm", "shipped"]
    from_twin = DemForceTable.from_folder(shipped)
    for name in ("_fx", "_fy", "_m", "_dfx", "_dfy", "_dm"):
        assert getattr(from_twin, name) == getattr(text, name)
    alone.write_bytes(b"\x93NUMPY damaged")
    with pytest.raises(TableError, match="not a table's binary twin"):
        DemForceTable.from_folder(shipped)
