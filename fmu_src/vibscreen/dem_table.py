"""DEM force tables: the versioned format, a validating loader, lookup by name or path, and
the replay a running screen uses (``DemTableReplay``: by exciter phase, rescaled).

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
import json
import math
import os
import shutil
from pathlib import Path

import numpy as np

from .native import kernel

__all__ = ["TableError", "TableNotFound", "DemForceTable", "DemTableReplay", "DemTableFamily",
           "FAMILIES_FILE", "families", "load_family", "FORMAT_NAME",
           "FORMAT_VERSION", "COLUMNS", "tables_dir", "available_tables", "find_table",
           "load_table", "load_replay", "default_table_path", "write_table", "is_path",
           "folder_digest"]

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
DEFAULT_TABLE_NAME = "production_19mm"     # a family (families.toml) and its reference table
# Families: tables of one set-up at several feeds under one name (the ore force then
# follows the ore holdup). [name] tables = [...]; the member of the family's own name is
# its reference table.
FAMILIES_FILE = "families.toml"
_DATA_FILE = "forces.csv"
_META_FILE = "metadata.json"


class TableError(ValueError):
    """A DEM force table is malformed; the message names the file and what is wrong."""


def tables_dir() -> Path:
    """The repository's dem_tables/ folder (overridable with VIBSCREEN_DEM_TABLES)."""
    env = os.environ.get("VIBSCREEN_DEM_TABLES")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "dem_tables"


def available_tables(folder: str | Path | None = None) -> list[str]:
    """Names of the table folders (those holding both data and metadata files; not hidden
    ones, such as a table being written under a temporary name)."""
    root = Path(folder) if folder is not None else tables_dir()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if not p.name.startswith(".")
                  and (p / _DATA_FILE).is_file() and (p / _META_FILE).is_file())


def default_table_path() -> Path | None:
    """Folder of the default table (DEFAULT_TABLE_NAME), or None if it is not there."""
    p = tables_dir() / DEFAULT_TABLE_NAME
    return p if (p / _DATA_FILE).is_file() and (p / _META_FILE).is_file() else None


class TableNotFound(TableError):
    """No table of that name or path; ``expected`` says what would be accepted."""

    def __init__(self, name_or_path, expected: str):
        self.name_or_path, self.expected = name_or_path, expected
        super().__init__(f"no DEM force table {str(name_or_path)!r}: expected {expected}")


def is_path(name_or_path: str | Path) -> bool:
    """Whether ``name_or_path`` is given as a path (a Path, an absolute path, or one with
    a path separator) rather than as the name of a shipped table or family. Only a path
    reaches outside the shipped tables: a bare name is never looked up in the current
    directory, where a folder of the same name would silently take its place."""
    if isinstance(name_or_path, Path):
        return True
    text = str(name_or_path)
    seps = [os.sep] + ([os.altsep] if os.altsep else [])
    return os.path.isabs(text) or any(sep in text for sep in seps)


def find_table(name_or_path: str | Path, folder: str | Path | None = None) -> Path:
    """The folder of a table given by path (``is_path``), or by name under ``folder``
    (default: the repository's dem_tables/; the FMU passes its resources' copy). Raises
    TableNotFound listing the tables there."""
    root = Path(folder) if folder is not None else tables_dir()
    names = available_tables(root)
    listing = ", ".join(names) if names else "(none are shipped in this build)"
    if is_path(name_or_path):
        p = Path(name_or_path)
        if p.is_dir():
            return p
        raise TableNotFound(name_or_path, f"a folder holding {_DATA_FILE} and {_META_FILE} "
                                          f"(no folder {str(p.resolve())!r}); or the name of a "
                                          f"shipped table: {listing}")
    if str(name_or_path) in names:
        return root / str(name_or_path)
    raise TableNotFound(name_or_path, f"the name of a shipped table, one of the tables in "
                                      f"{root}: {listing}; or a path to a table folder "
                                      "(absolute, or with a path separator such as "
                                      f"./{name_or_path})")


def folder_digest(folder: str | Path) -> str:
    """SHA-256 of a table folder's two files (forces.csv, then metadata.json), hex: what
    identifies a table that comes from outside the shipped ones."""
    import hashlib
    h = hashlib.sha256()
    for name in (_DATA_FILE, _META_FILE):
        with open(Path(folder) / name, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def load_table(name_or_path: str | Path, folder: str | Path | None = None) -> "DemForceTable":
    """Load a table by name (a folder of ``folder``, default dem_tables/) or by path."""
    return DemForceTable.from_folder(find_table(name_or_path, folder))


def families(folder: str | Path | None = None) -> dict:
    """{family name: [member table names]} of dem_tables/families.toml (or the folder's)."""
    import tomllib
    root = Path(folder) if folder is not None else tables_dir()
    path = root / FAMILIES_FILE
    if not path.is_file():
        return {}
    try:
        raw = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise TableError(f"{path}: not valid TOML: {e}") from None
    out = {}
    for name, spec in raw.items():
        tables = spec.get("tables") if isinstance(spec, dict) else None
        if not (isinstance(tables, list) and tables and all(isinstance(t, str) for t in tables)):
            raise TableError(f"{path}: [{name}] tables = {tables!r}; expected a list of table names")
        out[name] = tables
    return out


def load_family(name_or_path: str | Path, scale: float,
                folder: str | Path | None = None) -> "DemTableFamily":
    """The family of that name (families.toml), or one table (by name or path) as a family
    of one: what a Case 2 screen in a plant applies at its ore holdup."""
    fams = families(folder)
    name = str(name_or_path)
    if is_path(name_or_path) or name not in fams:   # a family's name wins over its table
        return load_replay(name_or_path, scale, folder).family()
    members = [load_replay(m, scale, folder) for m in fams[name]]
    ref = fams[name].index(name) if name in fams[name] else 0
    return DemTableFamily(members, source=f"family {name!r} ({', '.join(fams[name])})",
                          reference=ref)


def load_replay(name_or_path: str | Path, scale: float,
                folder: str | Path | None = None) -> "DemTableReplay":
    """The replay of a table (by name or path, as ``load_table``) at the machine's dem_scale
    ``scale``: what a Case 2 screen applies. Raises TableError (TableNotFound) naming the
    table and what is wrong."""
    try:
        table = load_table(name_or_path, folder)
    except OSError as e:
        raise TableError(f"{name_or_path}: {e}") from None
    return DemTableReplay(table, scale)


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
        self._fx = np.asarray(fx_n, dtype=float).tolist()
        self._fy = np.asarray(fy_n, dtype=float).tolist()
        self._m = np.asarray(m_nm, dtype=float).tolist()
        exc = metadata["excitation"]
        self.frequency_hz = float(exc["frequency_hz"])
        self.exciter_angle_at_t0_rad = float(exc["exciter_angle_at_t0_rad"])
        self._shift_s = self.exciter_angle_at_t0_rad / (2.0 * math.pi * self.frequency_hz)
        # the first sample sits half an interval after the window start
        self._offset = self._t0 + self._shift_s
        self._inv_h = 1.0 / self._h
        # slopes to the next sample, the last one wrapping to the first (periodic table)
        self._dfx = [b - a for a, b in zip(self._fx, self._fx[1:] + self._fx[:1])]
        self._dfy = [b - a for a, b in zip(self._fy, self._fy[1:] + self._fy[:1])]
        self._dm = [b - a for a, b in zip(self._m, self._m[1:] + self._m[:1])]

    # ---- replay ----
    def replay_samples(self) -> tuple:
        """What ``force_at`` interpolates, for the kernel's replay (kernel.TableReplay):
        the samples, their slopes to the next one, the time offset and 1 / interval."""
        return (self._fx, self._fy, self._m, self._dfx, self._dfy, self._dm, self._offset,
                self._inv_h)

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

    def mean_force(self) -> tuple[float, float, float]:
        n = self._n
        return (sum(self._fx) / n, sum(self._fy) / n, sum(self._m) / n)

    @classmethod
    def from_folder(cls, folder: str | Path) -> "DemForceTable":
        folder = Path(folder)
        meta = _read_metadata(folder / _META_FILE)
        cols = _read_columns(folder / _DATA_FILE, meta)
        _check_table(folder, cols, meta)
        return cls(cols["t_s"], cols["Fx_model_N"], cols["Fy_model_N"], cols["M_model_Nm"],
                   meta, source=str(folder))


class DemTableReplay:
    """A table as a running screen applies it: by exciter phase, rescaled to dem_scale.

    The table is replayed by exciter phase, so that a run-up or another speed meets the
    ore's force at the same point of the exciter's turn: the table's own time is
    phase / Omega_table, with Omega_table = 2 pi f of the table's excitation (the table's
    force_at applies its exciter angle at t = 0). Forces are rescaled from the table's
    dem_scale to ``scale``.

    ``force_at_phase`` is one value (one step's substeps); ``force`` takes arrays (a
    plan needs thousands of values at once). The table's replay is periodic linear
    interpolation between samples stamped at interval centres (the format's convention),
    so the samples are read back with force_at at those centres and the same
    interpolation is done on arrays. At construction the array replay is checked against
    force_at at 257 times spread over two periods of the table; if they differ by more
    than round-off the scalar loop is used instead.
    """

    def __init__(self, table, scale: float):
        self.table = table
        table_scale = float(table.metadata["dem_scale"])
        self.factor = float(scale) / table_scale
        self.scale = float(scale)
        self.omega_table = 2.0 * math.pi * float(table.frequency_hz)
        self._inv_omega = 1.0 / self.omega_table
        self._vectorised = self._build_arrays()
        # the same replay in the kernel, where a step's substeps read it
        self.kernel = kernel.TableReplay(*table.replay_samples(), self._inv_omega, self.factor)

    def family(self) -> "DemTableFamily":
        """This table alone as a family (its force scaled with the holdup)."""
        return DemTableFamily([self], source=str(self.table.source))

    @property
    def holdup_kg(self) -> float:
        """Ore on the decks in the table's steady window (its simulated size classes),
        rescaled to the machine (slice mass x scale)."""
        return self.scale * _metadata_number(self.table, ("loop", "mean_ore_mass_kg"))

    @property
    def feed_kg_s(self) -> float:
        """The run's feed of its simulated size classes, rescaled to the machine."""
        return self.scale * _metadata_number(self.table, ("run", "feed_kg_s"))

    @property
    def simulated_share(self) -> float:
        """The mass share of the whole feed (Table 1's classes) that the run simulated."""
        try:
            feed = self.table.metadata["run"]["config_values"]["feed"]
            simulated = {float(d) for d in self.table.metadata["run"]["size_classes_mm"]}
            share = dict(zip((float(d) for d in feed["diameters_mm"]),
                             (float(p) for p in feed["mass_percent"])))
            total = sum(share.values())
            value = sum(p for d, p in share.items() if d in simulated) / total
        except (KeyError, TypeError, ValueError, ZeroDivisionError, AttributeError):
            raise TableError(f"{self.table.source}: metadata run.config_values.feed and "
                             "run.size_classes_mm are missing or malformed: the share of the "
                             "feed the run simulated is unknown") from None
        if not 0.0 < value <= 1.0:
            raise TableError(f"{self.table.source}: the run simulated {value!r} of the feed; "
                             "expected a share in (0, 1]")
        return value

    def _build_arrays(self) -> bool:
        t = self.table
        h = float(t.sample_interval_s)
        n = int(round(float(t.period_total_s) / h))
        shift = float(t.exciter_angle_at_t0_rad) / self.omega_table
        self._offset = 0.5 * h + shift            # first sample: half an interval in
        self._inv_h = 1.0 / h
        self._n = n
        samples = getattr(t, "samples", None)
        if samples is not None:
            # a DemForceTable's nodes are its own sample times: its samples are the values
            self._samples = samples()
        else:
            nodes = self._offset + h * np.arange(n)
            self._samples = np.array([t.force_at(x) for x in nodes.tolist()], dtype=float)
        probe = np.linspace(-0.3, 2.3, 257) * float(t.period_total_s) + 0.1234 * h
        want = np.array([t.force_at(x) for x in probe.tolist()], dtype=float)
        got = self._interp(probe)
        scale = max(float(np.abs(want).max()), 1e-300)
        return bool(np.abs(got - want).max() <= 1e-12 * scale)

    def _interp(self, t_table: np.ndarray) -> np.ndarray:
        u = (t_table - self._offset) * self._inv_h
        i = np.floor(u)
        w = (u - i)[:, None]
        i = i.astype(np.int64) % self._n
        j = i + 1
        j[j == self._n] = 0
        f = self._samples
        return f[i] + w * (f[j] - f[i])

    def force(self, phase) -> np.ndarray:
        """(N, 3) forces (N, N, N m, model frame) at exciter phases (rad)."""
        ph = np.atleast_1d(np.asarray(phase, dtype=float))
        t_table = ph * self._inv_omega
        if self._vectorised:
            out = self._interp(t_table)
        else:
            force_at = self.table.force_at
            out = np.array([force_at(x) for x in t_table.tolist()],
                           dtype=float).reshape(-1, 3)
        if self.factor != 1.0:
            out *= self.factor
        return out

    def force_at_phase(self, phase: float) -> tuple:
        """(F_x, F_y, M) at one exciter phase, plain floats."""
        f0, f1, f2 = self.table.force_at(phase * self._inv_omega)
        k = self.factor
        return (f0 * k, f1 * k, f2 * k)

    def mean_force(self) -> np.ndarray:
        return self.factor * np.asarray(self.table.mean_force(), dtype=float)


def _metadata_number(table, keys) -> float:
    node = table.metadata
    try:
        for k in keys:
            node = node[k]
        value = float(node)
    except (KeyError, TypeError, ValueError):
        raise TableError(f"{table.source}: metadata {'.'.join(keys)} is missing or not a "
                         "number") from None
    if not (math.isfinite(value) and value > 0):
        raise TableError(f"{table.source}: metadata {'.'.join(keys)} = {value!r}; expected a "
                         "positive number")
    return value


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


def _read_columns(path: Path, meta: dict) -> dict[str, np.ndarray]:
    """The table's columns as float arrays. A well-formed file is parsed by numpy in one
    call (a long production window has tens of thousands of rows, and every FMU
    instantiation reads them); any file numpy does not take as it stands goes through the
    row-by-row reader, whose errors name the line and the column."""
    if not path.is_file():
        raise TableError(f"{path}: data file is missing")
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            header = [h.strip() for h in fh.readline().split(",")]
            if all(c in header for c in COLUMNS):
                data = np.loadtxt(fh, delimiter=",", dtype=float, ndmin=2)
                if (data.shape[0] >= 1 and data.shape[1] == len(header)
                        and np.isfinite(data).all()):
                    return {c: data[:, header.index(c)] for c in COLUMNS}
    except ValueError:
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
    with open(tmp / _DATA_FILE, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(COLUMNS))
        for row in zip(t_s, fx_dem_n, fy_dem_n, mz_dem_nm, ore_mass_kg):
            dem = [repr(float(row[0]))] + [f"{float(v):.9g}" for v in row[1:]]
            # the model columns are derived from the DEM columns exactly as written
            fx, fy, mz = (float(v) for v in dem[1:4])
            w.writerow([dem[0], repr(-s * fx), repr(s * fy), repr(-s * mz)] + dem[1:])
    (tmp / _META_FILE).write_text(json.dumps(meta, indent=2) + "\n")



class DemTableFamily:
    """DEM tables of one set-up run at several feed rates, and the ore force at any ore
    holdup between them (Case 2 in a plant, where the load follows the feeder).

    Each member is a replay (``DemTableReplay``) with the ore its run held on the decks in
    its steady window (``holdup_kg``, the simulated size classes, full machine) at its feed
    (``feed_kg_s``, the same classes). The empty deck is the zero member: no ore, no force.
    The force at a holdup m is the linear interpolation, at the same exciter phase, between
    the two members whose holdups bracket m:

        F(phase, m) = (1 - w) F_i(phase) + w F_j(phase),  w = (m - m_i) / (m_j - m_i)

    so it is each member's force exactly at that member's holdup, and goes to zero with the
    ore at an empty deck (F = (m / m_1) F_1 below the lightest member). Above the heaviest
    member it is that member's force scaled by m / m_last (the weight, and to first order
    the dynamic force, grow with the ore on the decks); ``beyond_largest`` says so, for the
    caller to warn once. ``weights`` is the one weighting of the members, used for the
    force (scalar or per-element holdups) and by the products (vibscreen.products).

    A single table whose metadata lacks its run's holdup or feed is a family that cannot
    follow a holdup (``fixed_reason`` says why): its own force, whatever the holdup.
    """

    BEYOND_REL_TOL = 1e-9      # a holdup this close above the heaviest run's is at it

    def __init__(self, members, source: str = "<memory>", reference: int = 0):
        if not members:
            raise TableError(f"{source}: a family needs at least one table")
        self.source = source
        self.reference = members[reference]
        self.fixed_reason = None
        try:
            laws = [(r.holdup_kg, r.feed_kg_s, r.simulated_share) for r in members]
        except TableError as e:
            if len(members) > 1:
                raise
            # one table without its run's holdup, feed or feed composition: its force as
            # it is, held
            self.fixed_reason = str(e)
            self.members = tuple(members)
            self.holdups_kg = self.feeds_kg_s = ()
            self.simulated_share = None
            self.kernel = kernel.FamilyForce([m.kernel for m in self.members])
            self._weights_at = (math.nan, None)
            self._force_at = (None, None)
            return
        order = sorted(range(len(members)), key=lambda k: laws[k][0])
        members = [members[k] for k in order]
        laws = [laws[k] for k in order]
        for a, b, la, lb in zip(members, members[1:], laws, laws[1:]):
            if not (lb[0] > la[0] and lb[1] > la[1]):
                raise TableError(
                    f"{source}: the steady holdup must grow with the feed; "
                    f"{a.table.source} holds {la[0]:.1f} kg at {la[1]:.3f} kg/s "
                    f"and {b.table.source} {lb[0]:.1f} kg at {lb[1]:.3f} kg/s")
        shares = {round(law[2], 12) for law in laws}
        if len(shares) != 1:
            raise TableError(f"{source}: the runs simulated different shares of the feed "
                             f"{sorted(shares)}; a family shares its set-up but the feed")
        freqs = {round(r.table.frequency_hz, 9) for r in members}
        if len(freqs) != 1:
            raise TableError(f"{source}: the tables were run at different frequencies {freqs}")
        self.members = tuple(members)
        self.holdups_kg = tuple(law[0] for law in laws)
        self.feeds_kg_s = tuple(law[1] for law in laws)
        self.simulated_share = laws[0][2]
        self._nodes_kg = (0.0,) + self.holdups_kg
        self._nodes_array = np.array(self._nodes_kg)
        self.kernel = kernel.FamilyForce([m.kernel for m in self.members])
        self._weights_at = (math.nan, None)      # the last holdup asked for and its weights
        self._force_at = (None, None)            # the last (phase, holdup) and its force

    def family(self) -> "DemTableFamily":
        return self

    @property
    def reference_holdup_kg(self) -> float:
        return 0.0 if self.fixed_reason is not None else self.reference.holdup_kg

    @property
    def largest_holdup_kg(self) -> float:
        return self.holdups_kg[-1]

    def beyond_largest(self, holdup_kg: float) -> bool:
        return (bool(self.holdups_kg)
                and holdup_kg > self.holdups_kg[-1] * (1.0 + self.BEYOND_REL_TOL))

    def weights(self, holdup_kg: float) -> list[float]:
        """Each member's weight at this holdup: the hat functions of linear interpolation
        on the nodes (0, m_1, ..., m_last), the last member's growing as m / m_last beyond.
        (The last holdup's are kept: a step asks for them at every substep readout.)"""
        if holdup_kg == self._weights_at[0]:
            return self._weights_at[1]
        out = self._weights(holdup_kg)
        self._weights_at = (holdup_kg, out)
        return out

    def _weights(self, holdup_kg: float) -> list[float]:
        if not self.holdups_kg:
            return [1.0]
        m, nodes = holdup_kg, self._nodes_kg
        out = []
        for k in range(1, len(nodes)):
            lo, at = nodes[k - 1], nodes[k]
            if lo < m <= at:
                w = (m - lo) / (at - lo)
            elif k + 1 < len(nodes):
                hi = nodes[k + 1]
                w = (hi - m) / (hi - at) if at < m < hi else 0.0
            else:
                w = m / at if m > at else 0.0
            out.append(w)
        return out

    def _weights_array(self, m: np.ndarray) -> list:
        """``weights`` for an array of holdups, by the same expressions."""
        if not self.holdups_kg:
            return [np.ones(m.size)]
        nodes = self._nodes_array
        out = []
        for k in range(1, nodes.size):
            lo, at = nodes[k - 1], nodes[k]
            w = np.where((m > lo) & (m <= at), (m - lo) / (at - lo), 0.0)
            if k + 1 < nodes.size:
                hi = nodes[k + 1]
                w = np.where((m > at) & (m < hi), (hi - m) / (hi - at), w)
            else:
                w = np.where(m > at, m / at, w)
            out.append(w)
        return out

    def force(self, phase, holdup_kg) -> np.ndarray:
        """(N, 3) forces at exciter phases, for one holdup (held over a step) or one holdup
        per phase (a plan's steps)."""
        n = np.size(phase)
        out = np.zeros((n, 3))
        if np.ndim(holdup_kg) == 0:
            for member, w in zip(self.members, self.weights(float(holdup_kg))):
                if w:
                    out += w * member.force(phase)
            return out
        for member, w in zip(self.members, self._weights_array(np.asarray(holdup_kg, dtype=float))):
            if w.any():
                out += w[:, None] * member.force(phase)
        return out

    def force_at_phase(self, phase: float, holdup_kg: float) -> tuple:
        """(F_x, F_y, M) at one exciter phase and holdup, plain floats. (The last one is
        kept: a step's start reads the force its previous step's end read.)"""
        if (phase, holdup_kg) != self._force_at[0]:
            self._force_at = ((phase, holdup_kg), self.kernel.forces(
                [phase], self.weights(holdup_kg), (0.0, 0.0, 0.0))[0])
        return self._force_at[1]

    def forces_at_phases(self, phases: list, holdup_kg: float, held) -> list:
        """(F_x, F_y, M) at each of a step's exciter phases for the holdup held over it,
        plus the external forces ``held`` (3 numbers): the kernel's loop."""
        return self.kernel.forces(phases, self.weights(holdup_kg), held)

    def mean_force(self, holdup_kg: float) -> np.ndarray:
        out = np.zeros(3)
        for member, w in zip(self.members, self.weights(holdup_kg)):
            if w:
                out = out + w * member.mean_force()
        return out
