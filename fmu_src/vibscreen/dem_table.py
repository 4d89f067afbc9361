"""DEM force tables: the versioned format and its validating loader and writer.

Finding a table by name or path and the families of tables is ``vibscreen.dem_catalogue``;
the replay a running screen applies (by exciter phase, rescaled, at its ore holdup) is
``vibscreen.dem_replay``.

A table is a folder with two files:

``forces.csv``
    Header row of column names (the unit is the name's suffix), then one row per sample.
    Samples are uniform in time; each is the mean over its interval, stamped at the
    interval's centre. Columns (format version 1):

    t_s              time from the start of the steady window (s)
    Fx_model_N       force of the ore on the screen, model frame, full machine (N)
    Fy_model_N       "
    M_model_Nm       moment about the empty screen's cm, model frame, full machine (N m)
    Fx_dem_N         the same force in the DEM frame, for the simulated slice (N)
    Fy_dem_N         "
    Mz_dem_Nm        "  (about the same point, +z of the DEM frame)
    ore_mass_kg      ore on the decks of the slice (kg)

    Model frame from DEM frame (parameter card): Fx = -s Fx_dem, Fy = s Fy_dem,
    M = -s Mz_dem with s = dem_scale (12): x is mirrored, the slice is 1/12 of the width.

``metadata.json``
    format, format_version, units of every column, frames, dem_scale, excitation
    (frequency and the exciter angle at t = 0), the deck motion, the loop (whole periods),
    the LIGGGHTS version, the hash of the rendered input, particle counts, time step, wall
    time, the checks, Case 1 ore properties, partition curves.

The table holds one steady window of whole excitation periods; the replay repeats it
beyond its end (and before its start), so ``force_at`` is defined for every t.

Alignment: the model's exciter force is F sin(Omega t + phi_0) where the FMU's own
excitation angle at its t = 0 is phi_0 = 0. The table's ``exciter_angle_at_t0_rad`` is the
exciter angle at the table's t = 0, so table time tau = t - exciter_angle_at_t0_rad / Omega.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import shutil
from pathlib import Path

import numpy as np

__all__ = ["TableError", "DemForceTable", "FORMAT_NAME", "FORMAT_VERSION", "COLUMNS",
           "DATA_FILE", "META_FILE", "TWIN_FILE", "write_table", "write_twin",
           "has_data", "folder_digest"]

FORMAT_NAME = "vibscreen-dem-force-table"
FORMAT_VERSION = 1
SUPPORTED_VERSIONS = (1,)
COLUMNS = {
    "t_s": "s",
    "Fx_model_N": "N",
    "Fy_model_N": "N",
    "M_model_Nm": "N m",
    "Fx_dem_N": "N",
    "Fy_dem_N": "N",
    "Mz_dem_Nm": "N m",
    "ore_mass_kg": "kg",
}
DATA_FILE = "forces.csv"
META_FILE = "metadata.json"
# The columns of forces.csv as parsed (in the order of COLUMNS), in NumPy's binary .npy:
# an FMU instantiation parses a long window's text in tens of milliseconds a table, the
# twin loads in one. It is named by the SHA-256 of the forces.csv it was parsed from.
# Beside that text it is read only while the text is unchanged; a folder without the text
# (an FMU's: build_fmu.py ships each table's twin in place of its text) holds one twin.
TWIN_FILE = "forces.{sha256}.npy"




class TableError(ValueError):
    """A DEM force table is malformed; the message names the file and what is wrong."""


class DemForceTable:
    """Replay of a validated table: ``force_at(t) -> (F_x, F_y, M)`` in the model frame.

    Linear interpolation on the uniform sample grid, periodic over the table. Plain Python
    floats and lists: a scalar call costs one floor, one modulo and three multiply-adds on
    precomputed slopes, with
    no numpy dispatch (it runs at every integrator substep).
    """

    def __init__(self, t_s, fx_n, fy_n, m_nm, metadata: dict, source: str = "<memory>"):
        self.source = source
        self.metadata = metadata
        n = len(t_s)
        if n < 2:
            raise TableError(f"{source}: {n} samples; a table needs at least 2")
        self._n = n
        self._h = (t_s[-1] - t_s[0]) / (n - 1)
        self._t0 = float(t_s[0])
        self.period_total_s = n * self._h
        columns = [np.asarray(c, dtype=float) for c in (fx_n, fy_n, m_nm)]
        self._fx, self._fy, self._m = (c.tolist() for c in columns)
        exc = metadata["excitation"]
        self.frequency_hz = float(exc["frequency_hz"])
        self.exciter_angle_at_t0_rad = float(exc["exciter_angle_at_t0_rad"])
        self._shift_s = self.exciter_angle_at_t0_rad / (2.0 * math.pi * self.frequency_hz)
        # the first sample sits half an interval after the window start
        self._offset = self._t0 + self._shift_s
        self._inv_h = 1.0 / self._h
        # slopes to the next sample, the last one wrapping to the first (periodic table)
        self._dfx, self._dfy, self._dm = ((np.roll(c, -1) - c).tolist() for c in columns)

    # ---- replay ----
    def replay_samples(self) -> tuple:
        """What ``force_at`` interpolates, for the kernel's replay (kernel.TableReplay):
        the samples, their slopes to the next one, the time offset and 1 / interval."""
        return (self._fx, self._fy, self._m, self._dfx, self._dfy, self._dm, self._offset,
                self._inv_h)

    def sample_times(self) -> np.ndarray:
        """The samples' times from the window's start (s): the centres of their intervals."""
        return self._t0 + self._h * np.arange(self._n)

    def samples(self) -> np.ndarray:
        """(n, 3) array of the samples (F_x N, F_y N, M N m), model frame, full machine."""
        return np.column_stack((self._fx, self._fy, self._m))

    def force_at(self, t: float) -> tuple[float, float, float]:
        """(F_x N, F_y N, M N m) on the screen at the FMU's time t, model frame, full machine."""
        u = (t - self._offset) * self._inv_h
        i = math.floor(u)
        w = u - i
        i %= self._n
        return (self._fx[i] + w * self._dfx[i], self._fy[i] + w * self._dfy[i],
                self._m[i] + w * self._dm[i])

    @property
    def sample_interval_s(self) -> float:
        return self._h

    @property
    def steady(self) -> bool:
        """False for tables of runs too short to level (the smoke run): pipeline tests only."""
        return bool(self.metadata["loop"].get("steady", False))

    @property
    def n_periods(self) -> int:
        return int(round(self.period_total_s * self.frequency_hz))

    def case1_ore(self):
        """The Case 1 ore of the same run (equations 1a-1f on the window's dumps, full
        machine), as vibscreen.loading.OreProperties: the alternative to Table 4's."""
        from .loading import OreProperties
        c = self.metadata.get("case1_ore")
        if not c:
            raise TableError(f"{self.source}: metadata has no case1_ore")
        return OreProperties(M_ore=c["M_ore_kg"], I_ore=c["I_ore_kg_m2"], a_ore=c["a_ore_m"],
                             h_ore=c["h_ore_m"])

    def screen(self):
        """(the empty screen, its deck geometry) the table's run was made for, as
        vibscreen.parameters' ScreenParameters and DeckGeometry; a table written before
        tables recorded their screen is the reference screen's (all its configurations were)."""
        from .parameters import (deck_geometry_from, reference_deck_geometry,
                                 reference_empty_screen, screen_from_paper_names)
        s = self.metadata.get("screen")
        if s is None:
            return reference_empty_screen(), reference_deck_geometry()
        try:
            return screen_from_paper_names(s), deck_geometry_from(s)
        except KeyError as e:
            raise TableError(f"{self.source}: metadata 'screen' has no {e.args[0]!r}") from None

    def mean_force(self) -> tuple[float, float, float]:
        n = self._n
        return (sum(self._fx) / n, sum(self._fy) / n, sum(self._m) / n)

    @classmethod
    def from_folder(cls, folder: str | Path) -> "DemForceTable":
        folder = Path(folder)
        meta = _read_metadata(folder / META_FILE)
        return cls._from_columns(folder, meta, _read_columns(folder, meta))

    @classmethod
    def _from_columns(cls, folder: Path, meta: dict, cols: dict) -> "DemForceTable":
        _check_table(folder, cols, meta)
        return cls(cols["t_s"], cols["Fx_model_N"], cols["Fy_model_N"], cols["M_model_Nm"],
                   meta, source=str(folder))


def _twins(folder: Path) -> list:
    return sorted(folder.glob(TWIN_FILE.format(sha256="*")))


def has_data(folder: str | Path) -> bool:
    """Whether a folder holds a table's data: forces.csv, or (an FMU's) one binary twin."""
    folder = Path(folder)
    return (folder / DATA_FILE).is_file() or len(_twins(folder)) == 1


def folder_digest(folder: str | Path) -> str:
    """SHA-256 of a table folder's two files (its data, then metadata.json), hex: what
    identifies a table that comes from outside the shipped ones. The data is forces.csv,
    or where the folder has only the binary twin, the twin."""
    folder = Path(folder)
    data = folder / DATA_FILE
    if not data.is_file():
        twins = _twins(folder)
        if len(twins) == 1:
            data = twins[0]
    h = hashlib.sha256()
    for path in (data, folder / META_FILE):
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def _read_metadata(path: Path) -> dict:
    if not path.is_file():
        raise TableError(f"{path}: metadata file is missing")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, RecursionError) as exc:      # JSONDecodeError, UnicodeDecodeError
        raise TableError(f"{path}: not valid JSON ({exc})") from None
    # Every level is checked for its type before it is read: a list where an object is
    # expected is a malformed table, not an AttributeError.
    if not isinstance(meta, dict):
        raise TableError(f"{path}: the metadata is a JSON {type(meta).__name__}; expected an "
                         "object with format, format_version, units, excitation, dem_scale, loop")
    if meta.get("format") != FORMAT_NAME:
        raise TableError(f"{path}: format {meta.get('format')!r}; expected {FORMAT_NAME!r}")
    version = meta.get("format_version")
    if version not in SUPPORTED_VERSIONS:
        raise TableError(f"{path}: unknown format_version {version!r}; this loader reads "
                         f"{list(SUPPORTED_VERSIONS)}")
    for key in ("units", "excitation", "dem_scale", "loop"):
        if key not in meta:
            raise TableError(f"{path}: metadata has no '{key}'")
    for key in ("units", "excitation", "loop"):
        if not isinstance(meta[key], dict):
            raise TableError(f"{path}: metadata '{key}' is a JSON {type(meta[key]).__name__}; "
                             "expected an object")
    units = meta["units"]
    for col, unit in COLUMNS.items():
        if col not in units:
            raise TableError(f"{path}: units has no entry for column '{col}' (expected "
                             f"'{unit}')")
        if units[col] != unit:
            raise TableError(f"{path}: column '{col}' is in '{units[col]}'; expected '{unit}'")
    exc = meta["excitation"]
    for key in ("frequency_hz", "exciter_angle_at_t0_rad"):
        v = exc.get(key)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise TableError(f"{path}: excitation.{key} = {v!r}; expected a finite number")
    if not exc["frequency_hz"] > 0:
        raise TableError(f"{path}: excitation.frequency_hz = {exc['frequency_hz']}; expected > 0")
    s = meta["dem_scale"]
    if not isinstance(s, (int, float)) or isinstance(s, bool) or not (0 < s < math.inf):
        raise TableError(f"{path}: dem_scale = {s!r}; expected a finite positive number")
    return meta


def _twin_path(path: Path, raw: bytes) -> Path:
    return path.with_name(TWIN_FILE.format(sha256=hashlib.sha256(raw).hexdigest()))


def _parsed(path: Path, raw: bytes, use_twin: bool = True) -> tuple:
    """(header, data) of forces.csv's bytes: data the (rows, columns) floats, from the
    twin where one of these bytes is beside the file, else by numpy; None where numpy's
    one call does not take the file as it stands (the row reader then says why)."""
    header = [h.strip() for h in raw.split(b"\n", 1)[0].decode("utf-8").split(",")]
    if not all(c in header for c in COLUMNS):
        return header, None
    twin = _twin_path(path, raw) if use_twin else None
    if twin is not None and twin.is_file():
        data = _load_twin(twin)
        if data is not None:
            return list(COLUMNS), data
        # a damaged twin: the text says the same
    data = np.loadtxt(io.StringIO(raw.decode("utf-8")), delimiter=",", dtype=float,
                      ndmin=2, skiprows=1)
    if not (data.ndim == 2 and data.shape[0] >= 1 and data.shape[1] == len(header)
            and np.isfinite(data).all()):
        return header, None
    return header, data


def _load_twin(twin: Path):
    """A twin's (rows, COLUMNS) floats; None where the file is not one."""
    try:
        data = np.load(twin, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    if not (data.ndim == 2 and data.dtype == np.float64 and data.shape[0] >= 1
            and data.shape[1] == len(COLUMNS) and np.isfinite(data).all()):
        return None
    return data


def write_twin(folder: str | Path, dest: str | Path | None = None) -> Path:
    """Write the binary twin (TWIN_FILE) of a table folder's forces.csv into ``dest``
    (default: the folder itself), removing any twin of other bytes there; returns its
    path. The table must be well-formed (TableError otherwise: a twin is made of what the
    loader reads)."""
    folder = Path(folder)
    dest = folder if dest is None else Path(dest)
    meta = _read_metadata(folder / META_FILE)
    path = folder / DATA_FILE
    if not path.is_file():
        raise TableError(f"{path}: data file is missing; a twin is made from it")
    raw = path.read_bytes()
    header, data = _parsed(path, raw, use_twin=False)
    if data is None:
        DemForceTable.from_folder(folder)      # the row reader names what is wrong, if anything
        raise TableError(f"{path}: not in the form numpy reads in one call; no twin written")
    # the whole table checked on the columns parsed once
    DemForceTable._from_columns(folder, meta, {c: data[:, header.index(c)] for c in COLUMNS})
    twin = dest / _twin_path(path, raw).name
    for old in _twins(dest):
        if old != twin:
            old.unlink()
    columns = np.ascontiguousarray(np.column_stack([data[:, header.index(c)] for c in COLUMNS]))
    tmp = twin.with_name(twin.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.save(fh, columns, allow_pickle=False)
    os.replace(tmp, twin)
    return twin


def _read_columns(folder: Path, meta: dict) -> dict[str, np.ndarray]:
    """The table's columns as float arrays. A well-formed file is parsed by numpy in one
    call (a long production window has tens of thousands of rows, and every FMU
    instantiation reads them), or read from its binary twin (TWIN_FILE) where one of its
    bytes is beside it, or is there in its place; any file numpy does not take as it
    stands goes through the row-by-row reader, whose errors name the line and the
    column."""
    path = folder / DATA_FILE
    if not path.is_file():
        twins = _twins(folder)
        if len(twins) == 1:
            data = _load_twin(twins[0])
            if data is None:
                raise TableError(f"{twins[0]}: not a table's binary twin (a (rows, "
                                 f"{len(COLUMNS)}) array of finite float64, NumPy's .npy)")
            return {c: data[:, k] for k, c in enumerate(COLUMNS)}
        raise TableError(f"{path}: data file is missing" + (
            f" (and {len(twins)} binary twins beside it, where one may stand in its place)"
            if twins else ""))
    raw = path.read_bytes()
    try:
        header, data = _parsed(path, raw)
        if data is not None:
            return {c: data[:, header.index(c)] for c in COLUMNS}
    except (ValueError, UnicodeDecodeError):
        pass
    try:
        cols = _read_columns_by_row(path)
    except UnicodeDecodeError as e:
        raise TableError(f"{path}: not UTF-8 text (byte {e.start}: {e.reason}); expected a CSV "
                         "file of numbers under a header row") from None
    return {c: np.asarray(v, dtype=float) for c, v in cols.items()}


def _read_columns_by_row(path: Path) -> dict[str, list[float]]:
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise TableError(f"{path}: file is empty") from None
        header = [h.strip() for h in header]
        missing = [c for c in COLUMNS if c not in header]
        if missing:
            raise TableError(f"{path}: missing column(s) {missing}; the header is {header}")
        idx = {c: header.index(c) for c in COLUMNS}
        cols: dict[str, list[float]] = {c: [] for c in COLUMNS}
        for row_no, row in enumerate(reader, start=2):
            if not row:
                continue
            if len(row) != len(header):
                raise TableError(f"{path}: line {row_no} has {len(row)} fields; the header has "
                                 f"{len(header)}")
            for c, k in idx.items():
                try:
                    v = float(row[k])
                except ValueError:
                    raise TableError(f"{path}: line {row_no}, column '{c}': {row[k]!r} is not "
                                     "a number") from None
                if not math.isfinite(v):
                    raise TableError(f"{path}: line {row_no}, column '{c}': non-finite value "
                                     f"{row[k]!r}")
                cols[c].append(v)
    return cols


def _check_table(folder: Path, cols: dict, meta: dict) -> None:
    t = np.asarray(cols["t_s"], dtype=float)
    n = len(t)
    if n < 2:
        raise TableError(f"{folder}: {n} samples; a table needs at least 2")
    bad = np.flatnonzero(~(np.diff(t) > 0))
    if bad.size:
        k = int(bad[0]) + 1
        raise TableError(f"{folder}: time is not increasing at row {k + 1} "
                         f"(t = {t[k - 1]} then {t[k]} s)")
    h = (t[-1] - t[0]) / (n - 1)
    expected = t[0] + np.arange(n) * h
    bad = np.flatnonzero(np.abs(t - expected) > 1e-6 * h)
    if bad.size:
        k = int(bad[0])
        raise TableError(f"{folder}: samples are not uniform in time: row {k + 2} has "
                         f"t = {t[k]} s, expected {expected[k]} s (interval {h} s)")
    if abs(t[0] - 0.5 * h) > 1e-6 * h:
        raise TableError(f"{folder}: the first sample is at t = {t[0]} s; expected half an "
                         f"interval ({0.5 * h} s) after the window start")
    f = meta["excitation"]["frequency_hz"]
    periods = n * h * f
    if abs(periods - round(periods)) > 1e-6 * max(1.0, periods) or round(periods) < 1:
        raise TableError(f"{folder}: the table spans {periods:.6f} excitation periods; a looped "
                         "window must hold a whole number of them")
    loop = meta["loop"]
    if loop.get("n_periods") != int(round(periods)):
        raise TableError(f"{folder}: loop.n_periods = {loop.get('n_periods')!r} but the data "
                         f"span {int(round(periods))} periods")
    s = float(meta["dem_scale"])
    # the model-frame columns must be the DEM-frame columns converted (catches sign slips)
    for name, dem, sign in (("Fx_model_N", "Fx_dem_N", -1.0), ("Fy_model_N", "Fy_dem_N", 1.0),
                            ("M_model_Nm", "Mz_dem_Nm", -1.0)):
        model = np.asarray(cols[name], dtype=float)
        converted = sign * s * np.asarray(cols[dem], dtype=float)
        ref = max(1.0, float(np.abs(cols[dem]).max()) * s)
        bad = np.flatnonzero(np.abs(model - converted) > 1e-6 * ref)
        if bad.size:
            k = int(bad[0])
            raise TableError(f"{folder}: row {k + 2}: {name} = {model[k]} is not "
                             f"{'-' if sign < 0 else ''}{s} x {dem} = {converted[k]}")


def write_table(folder: str | Path, t_s, fx_dem_n, fy_dem_n, mz_dem_nm, ore_mass_kg,
                metadata: dict, add_files=None) -> Path:
    """Write a table (DEM-frame slice data in; model-frame columns derived) atomically.

    The folder is written as a temporary sibling and renamed, so no half-written table is
    ever visible; an existing folder is not overwritten. ``add_files(folder)``, if given,
    writes further files (figures, inputs) into the temporary folder before the rename.
    """
    folder = Path(folder)
    if folder.exists():
        raise TableError(f"{folder} exists; refusing to overwrite a table")
    s = float(metadata["dem_scale"])
    meta = dict(metadata)
    meta["format"] = FORMAT_NAME
    meta["format_version"] = FORMAT_VERSION
    meta["units"] = dict(COLUMNS)
    tmp = folder.with_name(f".tmp_{folder.name}")
    if tmp.exists():
        raise TableError(f"{tmp} exists (a crashed earlier write?); remove it first")
    tmp.mkdir(parents=True)
    try:
        _write_files(tmp, t_s, fx_dem_n, fy_dem_n, mz_dem_nm, ore_mass_kg, meta, s)
        DemForceTable.from_folder(tmp)  # never ship a table the loader would reject
        if add_files is not None:
            add_files(tmp)
    except BaseException:
        shutil.rmtree(tmp)
        raise
    os.replace(tmp, folder)
    return folder


def _write_files(tmp: Path, t_s, fx_dem_n, fy_dem_n, mz_dem_nm, ore_mass_kg, meta: dict,
                 s: float) -> None:
    with open(tmp / DATA_FILE, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(COLUMNS))
        for row in zip(t_s, fx_dem_n, fy_dem_n, mz_dem_nm, ore_mass_kg):
            dem = [repr(float(row[0]))] + [f"{float(v):.9g}" for v in row[1:]]
            # the model columns are derived from the DEM columns exactly as written
            fx, fy, mz = (float(v) for v in dem[1:4])
            w.writerow([dem[0], repr(-s * fx), repr(s * fy), repr(-s * mz)] + dem[1:])
    (tmp / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")



