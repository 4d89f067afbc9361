"""Where DEM force tables are found: by name among the shipped tables (the repository's
dem_tables/, the FMU's resources) or by path, and their families (tables of one set-up at
several feeds, dem_tables/families.toml). A bare name never means a folder of the current
directory; only a path reaches outside the shipped tables."""
from __future__ import annotations

import os
from pathlib import Path

from .dem_replay import DemTableFamily, DemTableReplay
from .dem_table import DATA_FILE, META_FILE, DemForceTable, TableError, has_data

__all__ = ["DEFAULT_TABLE_NAME", "FAMILIES_FILE", "TableNotFound", "tables_dir",
           "available_tables", "default_table_path", "is_path", "find_table", "load_table",
           "families", "load_family", "load_replay", "regime_law", "speed_tables",
           "COMPLETED_BY", "fines_record_path"]

DEFAULT_TABLE_NAME = "production_19mm"     # a family (families.toml) and its reference table
# Families: tables of one set-up at several feeds under one name (the ore force then
# follows the ore holdup). [name] tables = [...]; the member of the family's own name is
# its reference table.
FAMILIES_FILE = "families.toml"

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
                  and has_data(p) and (p / META_FILE).is_file())


def default_table_path() -> Path | None:
    """Folder of the default table (DEFAULT_TABLE_NAME), or None if it is not there."""
    p = tables_dir() / DEFAULT_TABLE_NAME
    return p if has_data(p) and (p / META_FILE).is_file() else None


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
        raise TableNotFound(name_or_path, f"a folder holding {DATA_FILE} and {META_FILE} "
                                          f"(no folder {str(p.resolve())!r}); or the name of a "
                                          f"shipped table: {listing}")
    if str(name_or_path) in names:
        return root / str(name_or_path)
    raise TableNotFound(name_or_path, f"the name of a shipped table, one of the tables in "
                                      f"{root}: {listing}; or a path to a table folder "
                                      "(absolute, or with a path separator such as "
                                      f"./{name_or_path})")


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
                folder: str | Path | None = None, with_law: bool = True) -> "DemTableFamily":
    """The family of that name (families.toml), or one table (by name or path) as a family
    of one: what a Case 2 screen in a plant applies at its ore holdup. A family outside the
    shipped tables is given by path: a folder whose families.toml holds one family, or
    <folder>/<family name>. ``with_law`` false leaves its regime law out (to fit one)."""
    if is_path(name_or_path):
        p = Path(name_or_path)
        if not has_data(p):
            if (p / FAMILIES_FILE).is_file():
                names = sorted(families(p))
                if len(names) != 1:
                    raise TableNotFound(name_or_path, f"a folder whose {FAMILIES_FILE} holds "
                                        f"one family ({p / FAMILIES_FILE} holds {names}), or "
                                        f"<folder>/<family name>")
                return load_family(names[0], scale, p, with_law)
            if (p.parent / FAMILIES_FILE).is_file() and p.name in families(p.parent):
                return load_family(p.name, scale, p.parent, with_law)
        return load_replay(name_or_path, scale, folder).family()
    fams = families(folder)
    name = str(name_or_path)
    if name not in fams:   # a family's name wins over its table
        return load_replay(name_or_path, scale, folder).family()
    members = [load_replay(m, scale, folder) for m in fams[name]]
    ref = fams[name].index(name) if name in fams[name] else 0
    speeds = speed_tables(name, folder)
    family = DemTableFamily(members, source=f"family {name!r} ({', '.join(fams[name])}"
                            + (f"; at other speeds {', '.join(speeds)}" if speeds else "") + ")",
                            reference=ref,
                            speed_members=[load_replay(m, scale, folder) for m in speeds])
    if not with_law:
        return family
    family.regime_law = regime_law(name, folder)
    # a speed run completed by a fines record is the run the law was fitted against: the
    # classes the record adds ride the decks on that run's motion (vibscreen.dem_fines),
    # which is what the law says the whole bed does below lift-off
    runs = tuple(_member_parts(m)[0] for m in speeds)
    if family.regime_law is not None and family.regime_law.speed_tables != runs:
        raise TableError(f"{family.source}: its regime law {family.regime_law.source} was "
                         f"fitted against the runs at other speeds "
                         f"{list(family.regime_law.speed_tables)}, the family has {speeds}: "
                         "fit it again (python -m vibscreen.dem.regime_fit) with the family's "
                         "speed_tables")
    return family


def _family_spec(name: str, folder) -> tuple[Path, dict]:
    import tomllib
    root = Path(folder) if folder is not None else tables_dir()
    path = root / FAMILIES_FILE
    if not path.is_file():
        return path, {}
    spec = tomllib.loads(path.read_text()).get(name, {})
    return path, spec if isinstance(spec, dict) else {}


def speed_tables(name: str, folder: str | Path | None = None) -> list[str]:
    """The tables of a family's steady runs at other drive speeds (families.toml:
    speed_tables; dem_replay.DemTableFamily), [] where it has none."""
    path, spec = _family_spec(name, folder)
    tables = spec.get("speed_tables", [])
    if not (isinstance(tables, list) and all(isinstance(t, str) for t in tables)):
        raise TableError(f"{path}: [{name}] speed_tables = {tables!r}; expected a list of "
                         "table names")
    return tables


def regime_law(name: str, folder: str | Path | None = None):
    """The regime law of a family (families.toml: regime_law, a file relative to the
    tables' folder; vibscreen.bed_regime), or None where it has none."""
    from .bed_regime import RegimeLaw
    path, spec = _family_spec(name, folder)
    root = path.parent
    rel = spec.get("regime_law")
    if rel is None:
        return None
    if not isinstance(rel, str):
        raise TableError(f"{path}: [{name}] regime_law = {rel!r}; expected the path of a "
                         "regime law file relative to the tables' folder")
    try:
        return RegimeLaw.from_file(root / rel)
    except ValueError as e:
        raise TableError(f"{path}: [{name}] regime_law: {e}") from None


# A family member completed by a fines record: "<table> + <record path relative to the
# tables' folder>" (vibscreen.dem_fines)
COMPLETED_BY = " + "


def _member_parts(member) -> tuple:
    """(the table, the fines record's path relative to the tables' folder or None) of a
    families.toml member."""
    if not isinstance(member, str) or COMPLETED_BY not in member:
        return member, None
    table, record = member.split(COMPLETED_BY, 1)
    return table.strip(), record.strip()


def fines_record_path(member: str, folder: str | Path | None = None) -> Path | None:
    """The fines record a families.toml member names after COMPLETED_BY, or None."""
    record = _member_parts(member)[1]
    if record is None:
        return None
    return (Path(folder) if folder is not None else tables_dir()) / record


def load_replay(name_or_path: str | Path, scale: float,
                folder: str | Path | None = None) -> "DemTableReplay":
    """The replay of a table (by name or path, as ``load_table``) at the machine's dem_scale
    ``scale``: what a Case 2 screen applies; a member "<table> + <fines record>" is the
    table completed by the record (vibscreen.dem_fines). Raises TableError (TableNotFound)
    naming the table and what is wrong."""
    base = _member_parts(name_or_path)[0]
    record = fines_record_path(name_or_path, folder)
    try:
        table = load_table(base, folder)
    except OSError as e:
        raise TableError(f"{name_or_path}: {e}") from None
    if record is not None:
        from .dem_fines import complete_table, read_fines_record
        table = complete_table(table, read_fines_record(record))
    return DemTableReplay(table, scale)


