"""Build dist/VibratingScreen.fmu (FMI 2.0 co-simulation) and prove it valid.

    python build_fmu.py [--dest DIR]
    python build_fmu.py --screen SCREEN.toml [--tables DIR [--default-table NAME]] --dest DIR

1. pythonfmu 0.7 packs fmu_src/VibratingScreen.py, the vibscreen library (Python sources
   only) and the DEM tables of dem_tables/ (each table folder, not the run configs) as
   resources, each table's forces.csv as its binary twin (dem_table.TWIN_FILE, named by
   the text's SHA-256: an instantiation loads it instead of parsing the text), with
   canGetAndSetFMUstate and canSerializeFMUstate.
2. modelDescription.xml is completed where pythonfmu leaves gaps (docs/fmu.md):
   UnitDefinitions with display units (mm, deg, kN, Hz, ...), unit / displayUnit / min /
   max / description on the variables from the slave's INTERFACE table (whose screen
   values come from vibscreen.parameters.field_info), and InitialUnknowns.
3. The FMU is made fit for hosts that pythonfmu 0.7.0's own files are not fit for
   (docs/fmu.md, "Hosts"):
   - binaries/linux64/<model>.so is the loader compiled here from
     fmu_src/native/pythonfmu_loader.c (a C compiler is needed: gcc, cc or $CC), with
     pythonfmu's binary beside it as libpythonfmu-export.so: the loader finds and loads
     libpython itself (resources/python_runtime.txt records the building Python) and
     keeps pythonfmu's exit-time double free from happening;
   - resources/slavemodule.txt names resources/<model>_fmu_<digest>.py, written from
     fmu_src/fmu_entry.py: it loads the slave and its library under names of their own
     (the digest of the FMU's Python sources), so two FMUs, or one FMU unpacked twice, in
     one process each run their own code, whatever folder an importer has deleted.
   - resources/vibscreen/kernel*.so is the library's compiled one-step path,
     fmu_src/vibscreen/kernel.py compiled here by Cython for the building Python (where a
     host's Python cannot load it, the same kernel.py runs as Python: the same rows).
4. fmpy.validation.validate_fmu must report no problem, else the build fails (exit 1).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree import ElementTree as ET

ROOT = Path(__file__).resolve().parent
SRC = ROOT / "fmu_src"
SLAVE = SRC / "VibratingScreen.py"
TABLES = ROOT / "dem_tables"
LOADER_SOURCE = SRC / "native" / "pythonfmu_loader.c"
KERNEL_SOURCE = SRC / "vibscreen" / "kernel.py"
ENTRY_TEMPLATE = SRC / "fmu_entry.py"
REAL_BINARY = "libpythonfmu-export.so"     # pythonfmu's binary, beside the loader
PYTHONFMU_VERSION = "0.7.0"

# name: (SI base-unit exponents, {display unit: factor}) with display = factor * value.
UNITS = {
    "m": (dict(m=1), {"mm": 1e3}),
    "rad": (dict(rad=1), {"deg": 180.0 / math.pi}),
    "m/s": (dict(m=1, s=-1), {"mm/s": 1e3}),
    "rad/s": (dict(rad=1, s=-1), {"deg/s": 180.0 / math.pi, "Hz": 1.0 / (2.0 * math.pi),
                                  "rpm": 60.0 / (2.0 * math.pi)}),
    "m/s2": (dict(m=1, s=-2), {}),
    "rad/s2": (dict(rad=1, s=-2), {}),
    "N": (dict(kg=1, m=1, s=-2), {"kN": 1e-3}),
    "N.m": (dict(kg=1, m=2, s=-2), {"kN.m": 1e-3}),
    "kg": (dict(kg=1), {}),
    "kg/s": (dict(kg=1, s=-1), {"t/h": 3.6}),
    "W": (dict(kg=1, m=2, s=-3), {"kW": 1e-3}),
    "J/kg": (dict(m=2, s=-2), {"kWh/t": 1.0 / 3600.0}),
    "kg.m": (dict(kg=1, m=1), {}),
    "kg.m2": (dict(kg=1, m=2), {}),
    "N/m": (dict(kg=1, s=-2), {"kN/mm": 1e-6}),
    "N.s/m": (dict(kg=1, s=-1), {}),
    "Hz": (dict(s=-1), {"rpm": 60.0}),
    "s": (dict(s=1), {"ms": 1e3}),
    "1": (dict(), {}),
}
# The library writes units with spaces; FMI names them with dots.
UNIT_NAME = {"kg m2": "kg.m2", "N s/m": "N.s/m", "N m": "N.m"}


def _fmu_unit(unit):
    if unit is None:
        return None
    name = UNIT_NAME.get(unit, unit)
    if name not in UNITS:
        raise SystemExit(f"build_fmu: unit {unit!r} has no UnitDefinition; add it to UNITS")
    return name


def _stage(stage: Path, tables_folder: Path | None = TABLES, starts: dict | None = None,
           class_sizes=None) -> list[Path]:
    """Copy what the FMU needs at run time into stage/; return the project files:
    the library, the tables of ``tables_folder`` and, for a screen's own FMU, its start
    values (vibscreen.interface.PARAMETER_STARTS_FILE)."""
    sys.path.insert(0, str(SRC))
    from vibscreen.dem_catalogue import FAMILIES_FILE, available_tables, fines_record_path
    from vibscreen.dem_table import DATA_FILE, write_twin
    from vibscreen.interface import CLASS_SIZES_FILE, CLASS_SIZES_MM, PARAMETER_STARTS_FILE
    lib = stage / "vibscreen"
    # the compiled one-step path is compiled for the FMU below, not copied from an install
    skip = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "*.so", "*.c")

    def ignore(folder, names):
        # vibscreen.dem runs LIGGGHTS; the FMU only reads the tables it made.
        extra = {"dem"} if Path(folder) == SRC / "vibscreen" else set()
        return set(skip(folder, names)) | extra

    shutil.copytree(SRC / "vibscreen", lib, ignore=ignore)
    compile_kernel(lib)
    files = [lib]
    # the table folders (data and metadata) and the families naming them; not the run
    # configurations, probes, checkpoints or the two-way iterations' working tables
    tables = ([] if tables_folder is None else
              [tables_folder / name for name in available_tables(tables_folder)])
    if tables:
        dest = stage / "dem_tables"
        dest.mkdir()
        for d in tables:
            # the metadata, and the data as the text's binary twin, which an instantiation
            # loads in a millisecond where the text takes tens to parse
            # (vibscreen.dem_table.TWIN_FILE); not the run's inputs, records or charts
            shutil.copytree(d, dest / d.name, ignore=shutil.ignore_patterns(
                "__pycache__", "inputs", "records", "*.png", "*.npy", DATA_FILE))
            write_twin(d, dest / d.name)
        if (tables_folder / FAMILIES_FILE).is_file():
            shutil.copy(tables_folder / FAMILIES_FILE, dest / FAMILIES_FILE)
            # each family's regime law, at the path families.toml gives it
            import tomllib
            for spec in tomllib.loads((tables_folder / FAMILIES_FILE).read_text()).values():
                if not isinstance(spec, dict):
                    continue
                # and the fines records completing its members (vibscreen.dem_fines)
                records = [fines_record_path(m, tables_folder) for m in
                           spec.get("tables", []) + spec.get("speed_tables", [])]
                rels = [spec.get("regime_law")] + [str(r.relative_to(tables_folder))
                                                   for r in records if r is not None]
                for rel in filter(None, rels):
                    (dest / rel).parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy(tables_folder / rel, dest / rel)
        files.append(dest)
    if starts:
        path = stage / PARAMETER_STARTS_FILE
        path.write_text(json.dumps(starts, indent=1) + "\n", encoding="utf-8")
        files.append(path)
    if class_sizes is not None and tuple(class_sizes) != CLASS_SIZES_MM:
        path = stage / CLASS_SIZES_FILE
        path.write_text(json.dumps(list(class_sizes)) + "\n", encoding="utf-8")
        files.append(path)
    return files


def screen_class_sizes(screen_file: Path) -> tuple:
    """The size classes of a screen file's feed (its per-class flows), largest first."""
    sys.path.insert(0, str(SRC))
    from vibscreen.screen_file import load_screen_file
    diameters = load_screen_file(screen_file)["feed"]["diameters_mm"]
    return tuple(sorted((float(d) for d in diameters), reverse=True))


def screen_starts(screen_file: Path, tables_folder: Path | None, default_table=None):
    """(the start values of a screen's own FMU, the notes to print): the screen file's
    parameters (vibscreen.screen_file) and feed; with a tables folder (the tables of that
    screen's DEM runs), ore_mode 2 on ``default_table`` (or the folder's only table or
    family), its dem_scale and its Case 1 ore; without, ore_mode 0 (empty). The whole set is
    checked as the FMU checks it at initialisation, so that the FMU starts from valid values."""
    sys.path.insert(0, str(SRC))
    from vibscreen.dem_catalogue import available_tables, families, load_family
    from vibscreen.interface import (config_from_parameters, interface_with_starts,
                                     parameter_defaults)
    from vibscreen.screen_file import fmu_parameters, load_screen_file
    raw = load_screen_file(screen_file)
    starts, _ = fmu_parameters(raw)
    starts["feed_rate"] = float(raw["feed"]["rate_t_per_h"]) / 3.6
    notes = [f"parameters and feed_rate ({starts['feed_rate'] * 3.6:g} t/h) from {screen_file}"]
    if tables_folder is None:
        starts["ore_mode"] = 0
        notes.append("no tables (--tables): ore_mode starts at 0 (empty); M_ore, I_ore, a_ore, "
                     "h_ore are the reference screen's (Table 4): set them for ore_mode 1")
    else:
        names = sorted(set(families(tables_folder)) | set(available_tables(tables_folder)))
        choices = sorted(families(tables_folder)) or names
        if default_table is None:
            if len(choices) != 1:
                raise SystemExit(f"build_fmu: {tables_folder} holds {choices or 'no tables'}: "
                                 "expected one table or family, or --default-table naming one")
            default_table = choices[0]
        elif default_table not in names:
            raise SystemExit(f"build_fmu: --default-table {default_table!r} is not in "
                             f"{tables_folder}: expected one of {names}")
        family = load_family(default_table, 1.0, tables_folder)
        reference = family.reference.table
        ore = reference.case1_ore()
        starts.update(ore_mode=2, dem_table=default_table,
                      dem_scale=float(reference.metadata["dem_scale"]), M_ore=ore.M_ore,
                      I_ore=ore.I_ore, a_ore=ore.a_ore, h_ore=ore.h_ore)
        notes.append(f"ore_mode 2 on {default_table!r} of {tables_folder} (dem_scale "
                     f"{starts['dem_scale']:g}); M_ore, I_ore, a_ore, h_ore: its Case 1 ore")
    values = parameter_defaults(interface_with_starts(starts))
    try:
        config_from_parameters(values, tables_dir=tables_folder)
    except ValueError as e:
        raise SystemExit(f"build_fmu: the screen's start values do not make a valid FMU: {e}")
    return starts, notes


def _fmt(x: float) -> str:
    return repr(float(x))


def _start_text(tag: str, value) -> str:
    if tag == "Real":
        return _fmt(value)
    if tag == "Boolean":
        return "true" if value else "false"
    return str(int(value)) if tag == "Integer" else str(value)


def complete_model_description(xml_text: bytes, interface) -> bytes:
    """Add units, ranges, descriptions and InitialUnknowns to pythonfmu's XML."""
    root = ET.fromstring(xml_text)
    spec_of = {s["name"]: s for s in interface}
    used = set()
    variables = root.find("ModelVariables")
    for sv in variables.findall("ScalarVariable"):
        spec = spec_of.get(sv.get("name"))
        if spec is None:
            raise SystemExit(f"build_fmu: variable {sv.get('name')!r} is not in INTERFACE")
        if not spec.get("description"):
            raise SystemExit(f"build_fmu: variable {spec['name']!r} has no description")
        sv.set("description", spec["description"])
        typed = sv[0]
        if typed.get("start") is not None:   # a screen's own FMU declares its own starts
            typed.set("start", _start_text(typed.tag, spec["start"]))
        unit = _fmu_unit(spec.get("unit"))
        if typed.tag == "Real" and unit is not None:
            typed.set("unit", unit)
            used.add(unit)
            display = spec.get("display")
            if display is not None:
                if display not in UNITS[unit][1]:
                    raise SystemExit(f"build_fmu: {spec['name']}: display unit {display!r} is "
                                     f"not defined for {unit!r}")
                typed.set("displayUnit", display)
        for key in ("min", "max"):
            bound = spec.get(key)
            if bound is None or (isinstance(bound, float) and math.isinf(bound)):
                continue
            if typed.tag == "Real":
                typed.set(key, _fmt(bound))
            elif typed.tag == "Integer":
                typed.set(key, str(int(bound)))
    # UnitDefinitions come right after CoSimulation (FMI 2.0 schema order).
    units_el = ET.Element("UnitDefinitions")
    for name in sorted(used):
        base, displays = UNITS[name]
        u = ET.SubElement(units_el, "Unit", name=name)
        ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in base.items()})
        for dname, factor in displays.items():
            ET.SubElement(u, "DisplayUnit", name=dname, factor=_fmt(factor))
    children = list(root)
    cs_index = [c.tag for c in children].index("CoSimulation")
    root.insert(cs_index + 1, units_el)
    # InitialUnknowns: every output is calculated at initialisation from the parameters.
    structure = root.find("ModelStructure")
    outputs = structure.find("Outputs")
    if structure.find("InitialUnknowns") is None:
        iu = ET.SubElement(structure, "InitialUnknowns")
        for unknown in outputs.findall("Unknown"):
            ET.SubElement(iu, "Unknown", index=unknown.get("index"))
    for el in root.iter():   # drop pythonfmu's pretty-printing before printing again
        if el.text is not None and not el.text.strip():
            el.text = None
        if el.tail is not None and not el.tail.strip():
            el.tail = None
    return parseString(ET.tostring(root, encoding="UTF-8")).toprettyxml(
        indent="  ", encoding="UTF-8")


def build(dest: Path = ROOT / "dist", screen_file: Path | None = None,
          tables_folder: Path | None = None, default_table: str | None = None) -> Path:
    """Build, complete and validate the FMU; return its path. Raises SystemExit on problems.
    Without a screen file: the reference screen with the tables of dem_tables/; with one, that
    screen's FMU (``screen_starts``), with the tables of ``tables_folder`` (or none)."""
    sys.path.insert(0, str(SRC))
    import VibratingScreen  # noqa: E402 - the slave's INTERFACE table
    from vibscreen.fmu_state import MAX_BYTES
    from vibscreen.interface import interface_with_starts, make_interface
    interface, starts, sizes = VibratingScreen.INTERFACE, None, None
    if screen_file is not None:
        starts, notes = screen_starts(Path(screen_file), tables_folder, default_table)
        sizes = screen_class_sizes(Path(screen_file))
        interface = interface_with_starts(starts, source=Path(screen_file).name,
                                          interface=make_interface(sizes))
        for note in notes:
            print(f"build_fmu: {note}")
    elif tables_folder is not None:
        raise SystemExit("build_fmu: --tables needs --screen (the tables are a screen's)")
    folder = TABLES if screen_file is None else tables_folder

    return build_slave(SLAVE, interface, dest, stage=lambda d: _stage(d, folder, starts, sizes),
                       max_state_bytes=MAX_BYTES, answers_time_vr=True,
                       canGetAndSetFMUstate=True, canSerializeFMUstate=True)


def build_slave(slave: Path, interface, dest: Path, stage=None, require=("numpy",),
                max_state_bytes=None, answers_time_vr=False, **capabilities) -> Path:
    """Build any pythonfmu slave whose variables an INTERFACE table describes (the screen's
    or the plant examples'), complete its modelDescription, make it fit for hosts (the
    loader and the entry module, module docstring), validate it and install it at
    dest/<slave name>.fmu. ``stage(folder)`` copies extra run-time files and returns them;
    ``require`` are the modules the loader checks in an interpreter it starts itself;
    ``max_state_bytes``: the largest serialised FMU state, which the loader refuses to
    pass on beyond (None: no bound); ``answers_time_vr``: the slave's get_real answers the
    valueReference after its last variable with its time, which the loader then gives for
    fmi2LastSuccessfulTime (else pythonfmu's)."""
    import pythonfmu
    from pythonfmu.builder import FmuBuilder
    if pythonfmu.__version__ != PYTHONFMU_VERSION:
        # The loader and the entry module are written around this version's binary (its
        # finalizePythonInterpreter, the way it finds the slave class and its references).
        raise SystemExit(f"build_fmu: pythonfmu {pythonfmu.__version__} is installed; the "
                         f"FMU's loader and entry module are written for pythonfmu "
                         f"{PYTHONFMU_VERSION} (pyproject.toml pins it)")
    if sys.platform != "linux":
        raise SystemExit(f"build_fmu: builds on Linux only (sys.platform is {sys.platform!r}): "
                         "the FMU's linux64 loader is compiled here")
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    name = Path(slave).stem
    with tempfile.TemporaryDirectory(prefix=f"{name}_fmu_") as tmp:
        tmp = Path(tmp)
        stage_dir = tmp / "stage"
        stage_dir.mkdir()
        project_files = stage(stage_dir) if stage is not None else []
        loader = compile_loader(tmp / "loader")
        raw = FmuBuilder.build_FMU(slave, dest=tmp / "raw", project_files=project_files,
                                   canHandleVariableCommunicationStepSize=True,
                                   canInterpolateInputs=False, **capabilities)
        # Completed and validated in the temporary folder, then moved into place: a failed
        # build leaves the previous FMU (or none), never a half-written or invalid one.
        staged = tmp / f"{name}.fmu"
        with zipfile.ZipFile(raw) as zin, zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as zout:
            entry_name, entry_text = entry_module(zin, name)
            binaries = [n for n in zin.namelist()
                        if n.startswith("binaries/linux64/") and n.endswith(".so")]
            if len(binaries) != 1:
                raise SystemExit(f"build_fmu: expected one binaries/linux64/*.so in "
                                 f"pythonfmu's {name}.fmu, found {binaries}")
            for item in zin.infolist():
                data = zin.read(item.filename)
                if item.filename == "modelDescription.xml":
                    data = complete_model_description(data, interface)
                    variables = variables_text(data, max_state_bytes, answers_time_vr)
                elif item.filename == "resources/slavemodule.txt":
                    data = (entry_name + "\n").encode()
                elif item.filename == binaries[0]:
                    real = zipfile.ZipInfo(f"binaries/linux64/{REAL_BINARY}", item.date_time)
                    real.external_attr = item.external_attr
                    real.compress_type = zipfile.ZIP_DEFLATED
                    zout.writestr(real, data)
                    data = loader
                zout.writestr(item, data)
            for path, text in ((f"resources/{entry_name}.py", entry_text),
                               ("resources/python_runtime.txt", python_runtime_text(require)),
                               ("resources/variables.txt", variables)):
                info = zipfile.ZipInfo(path, zin.getinfo("modelDescription.xml").date_time)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zout.writestr(info, text)
        from fmpy.validation import validate_fmu
        problems = validate_fmu(str(staged))
        if problems:
            raise SystemExit(f"build_fmu: fmpy.validation.validate_fmu found problems in the "
                             f"completed {name}.fmu (not installed):\n  " + "\n  ".join(problems))
        out = dest / f"{name}.fmu"
        partial = dest / f".{name}.fmu.partial"
        shutil.copyfile(staged, partial)      # same folder as the target: the rename is atomic
        os.replace(partial, out)
    return out


def _compile(what: str, source: Path, out: Path, flags: list, libs: tuple = ()) -> None:
    """Compile a C source into the shared library ``out`` (gcc, cc or $CC)."""
    cc = shlex.split(os.environ.get("CC", "")) or \
        [shutil.which("gcc") or shutil.which("cc") or ""]
    if not cc[0] or shutil.which(cc[0]) is None:
        raise SystemExit(f"build_fmu: a C compiler is needed for {what} "
                         f"({source.relative_to(ROOT) if source.is_relative_to(ROOT) else source.name}): "
                         "install gcc, or set CC "
                         f"(CC is {os.environ.get('CC')!r})")
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = cc + ["-shared", "-fPIC", "-O2", "-Wall", "-Wextra", *flags, str(source),
                "-o", str(out), *libs]
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0 or not out.is_file():
        raise SystemExit(f"build_fmu: compiling {what} failed (exit {run.returncode}):\n  "
                         + " ".join(cmd) + "\n" + run.stdout + run.stderr)


def compile_loader(folder: Path) -> bytes:
    """fmu_src/native/pythonfmu_loader.c compiled into a shared library (its bytes)."""
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    out = folder / "pythonfmu_loader.so"
    _compile("the FMU's loader", LOADER_SOURCE, out,
             ["-std=c99", f"-I{headers}"], ("-ldl", "-lpthread"))
    return out.read_bytes()


def compile_kernel(package: Path) -> Path:
    """fmu_src/vibscreen/kernel.py compiled by Cython as the extension module
    vibscreen.kernel of the building Python, into the staged package (beside its source,
    which hosts whose Python cannot load it run). -ffp-contract=off: no fused
    multiply-adds, so the compiled and the Python runs give the same rows bitwise."""
    import sysconfig
    try:
        from Cython.Compiler.Main import CompilationOptions, compile_single
    except ImportError:
        raise SystemExit("build_fmu: Cython is needed to compile the FMU's kernel "
                         f"({KERNEL_SOURCE.relative_to(ROOT)}): pip install cython (the "
                         "project's test extra has it); hosts need no Cython") from None
    c_file = package / "kernel.c"
    result = compile_single(str(package / "kernel.py"),
                            CompilationOptions(language_level=3, output_file=str(c_file)),
                            full_module_name="vibscreen.kernel")
    if result.num_errors or not c_file.is_file():
        raise SystemExit(f"build_fmu: Cython could not compile {KERNEL_SOURCE.relative_to(ROOT)}")
    out = package / ("kernel" + sysconfig.get_config_var("EXT_SUFFIX"))
    try:
        _compile("the library's compiled one-step path", c_file, out,
                 ["-std=c99", "-ffp-contract=off", "-Wno-unused-function",
                  f"-I{sysconfig.get_paths()['include']}"])
    finally:
        c_file.unlink()
    return out


def entry_module(fmu: zipfile.ZipFile, name: str) -> tuple[str, str]:
    """(module name, source) of the FMU's entry module (fmu_src/fmu_entry.py): named after
    a digest of every Python source in the resources and the template, so that each build
    has names of its own in a process."""
    resources = [n for n in fmu.namelist() if n.startswith("resources/") and n != "resources/"]
    sources = sorted(n for n in resources if n.endswith((".py", ".so")))
    template = ENTRY_TEMPLATE.read_text(encoding="utf-8")
    digest = hashlib.sha256(template.encode())
    for n in sources:
        digest.update(n.encode() + b"\0" + fmu.read(n) + b"\0")
    module = f"{name}_fmu_{digest.hexdigest()[:12]}"
    # pythonfmu names the model after the slave class it chose (the Fmi2Slave subclass of
    # the module with the longest hierarchy: a plant slave derives from PlantSlave)
    cs = ET.fromstring(fmu.read("modelDescription.xml")).find("CoSimulation")
    cls = cs.get("modelIdentifier") if cs is not None else None
    slave_text = fmu.read(f"resources/{name}.py").decode("utf-8")
    if not cls or not re.search(rf"^class {re.escape(cls)}\(", slave_text, re.MULTILINE):
        raise SystemExit(f"build_fmu: pythonfmu's modelDescription names the slave class "
                         f"{cls!r}, which {name}.py does not declare")
    tops = sorted({n.split("/")[1] for n in resources if n.count("/") >= 2 or n.endswith(".py")})
    packages = [t for t in tops if f"resources/{t}/__init__.py" in resources]
    modules = [t[:-3] for t in tops if t.endswith(".py") and t[:-3] != name]
    config = dict(slave=name, cls=cls, isolate=packages + modules,
                  # pythonfmu's package is imported as its __init__ does (its __main__ and
                  # csvbuilder import pythonfmu by its plain name); every other package whole.
                  walk=[p for p in packages if p != "pythonfmu"])
    text, n_config = re.subn(r"^_CONFIG = \{\}  # build_fmu.py writes this line$",
                             f"_CONFIG = {config!r}", template, flags=re.MULTILINE)
    text, n_class = re.subn(r"^SlaveClass = _SLAVE_CLASS ", f"{cls} = _SLAVE_CLASS ",
                            text, flags=re.MULTILINE)
    if (n_config, n_class) != (1, 1):
        raise SystemExit(f"build_fmu: {ENTRY_TEMPLATE.relative_to(ROOT)} lost its marked lines "
                         f"(found {n_config} _CONFIG and {n_class} SlaveClass lines, expected 1 each)")
    return module, text


def variables_text(model_description: bytes, max_state_bytes=None,
                   answers_time_vr=False) -> str:
    """resources/variables.txt: valueReference, type, causality and name of every variable
    of the modelDescription, for the loader, which refuses a call naming a variable that is
    not the FMU's or not of the call's type before pythonfmu sees it, and holds the
    parameters' and inputs' values for reads (fmu_src/native/pythonfmu_loader.c reads it;
    valueReferences from 0 in order), the modelDescription's guid, which fmi2Instantiate
    must be given, the largest serialised state, which it refuses to pass on beyond, and
    the valueReference at which the slave gives its time."""
    rows = sorted((int(sv.get("valueReference")), sv[0].tag, sv.get("causality", "local"),
                   sv.get("name"))
                  for sv in ET.fromstring(model_description).iter("ScalarVariable"))
    if [row[0] for row in rows] != list(range(len(rows))):
        raise SystemExit("build_fmu: the valueReferences are not 0, 1, 2, ... in order: "
                         f"{[row[0] for row in rows][:10]}...")
    bad = [row[3] for row in rows if any(c.isspace() for c in row[3])]
    if bad:
        raise SystemExit(f"build_fmu: variable names with white space: {bad}")
    lines = ["# the FMU's loader reads this: guid G, max_state_bytes N, time_vr N, then "
             "valueReference type causality name",
             f"guid {ET.fromstring(model_description).get('guid')}"]
    if max_state_bytes is not None:
        lines.append(f"max_state_bytes {int(max_state_bytes)}")
    if answers_time_vr:
        lines.append(f"time_vr {len(rows)}")
    lines += [" ".join(map(str, row)) for row in rows]
    return "\n".join(lines) + "\n"


def python_runtime_text(require=("numpy",)) -> str:
    """resources/python_runtime.txt: the building Python, for the loader in a host that has
    no Python (fmu_src/native/pythonfmu_loader.c reads it)."""
    import importlib.util
    import site
    import sysconfig
    version = f"{sys.version_info[0]}.{sys.version_info[1]}"
    soname = sysconfig.get_config_var("INSTSONAME") or ""
    if ".so" not in soname:       # a static build names its .a here
        soname = f"libpython{version}{getattr(sys, 'abiflags', '')}.so.1.0"
    libpython = ""
    for folder in (sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LIBPL")):
        if folder and os.path.isfile(os.path.join(folder, soname)):
            libpython = os.path.join(folder, soname)
            break
    sitedirs = [p for p in site.getsitepackages() if os.path.isdir(p)]
    for module in require:
        spec = importlib.util.find_spec(module)
        if spec is None:
            raise SystemExit(f"build_fmu: {module} (needed by the FMU at run time) is not "
                             f"importable by the building Python {sys.executable}")
        if spec.submodule_search_locations:      # a package: the folder that holds it
            where = os.path.dirname(os.path.abspath(spec.submodule_search_locations[0]))
        else:
            where = os.path.dirname(os.path.abspath(spec.origin))
        if where not in sitedirs:
            sitedirs.append(where)
    lines = ["# The Python that built this FMU, for its loader (binaries/linux64) in a host",
             "# without Python: see docs/fmu.md. PYTHONFMU_LIBPYTHON overrides libpython.",
             f"version={version}", f"libpython={libpython}", f"soname={soname}",
             f"home={sys.base_prefix}"]
    lines += [f"sitedir={p}" for p in sitedirs] + [f"require={m}" for m in require]
    return "\n".join(lines) + "\n"


def interface_markdown() -> str:
    """The FMU's variables as a Markdown table (for docs/fmu.md), from INTERFACE."""
    sys.path.insert(0, str(SRC))
    import VibratingScreen

    def num(x):
        if x is None or (isinstance(x, float) and math.isinf(x)):
            return ""
        if isinstance(x, bool):
            return str(x).lower()
        if isinstance(x, float):
            return f"{x:.6g}"
        return str(x)

    lines = ["| name | causality | type | unit (display) | start | min | max | description |",
             "|---|---|---|---|---|---|---|---|"]
    for s in VibratingScreen.INTERFACE:
        unit = _fmu_unit(s.get("unit")) or ""
        if s.get("display"):
            unit += f" ({s['display']})"
        start = s.get("start", "") if s["causality"] != "output" else ""
        start = f'"{start}"' if isinstance(start, str) and start else num(start)
        lines.append(f"| `{s['name']}` | {s['causality']} | {s['type']} | {unit} | {start} | "
                     f"{num(s.get('min'))} | {num(s.get('max'))} | {s['description']} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dest", type=Path, default=ROOT / "dist",
                        help="folder for VibratingScreen.fmu (default: dist/)")
    parser.add_argument("--screen", type=Path, default=None,
                        help="a screen file (vibscreen.screen_file): build that screen's FMU, "
                             "its parameters' start values from the file")
    parser.add_argument("--tables", type=Path, default=None,
                        help="with --screen: the folder of that screen's DEM tables (made by "
                             "vibscreen.dem.postprocess from the runs of its DEM "
                             "configuration); without, the FMU starts empty (ore_mode 0)")
    parser.add_argument("--default-table", default=None,
                        help="with --tables holding several: the table or family dem_table "
                             "starts at")
    parser.add_argument("--interface-md", action="store_true",
                        help="print the variable table as Markdown instead of building")
    args = parser.parse_args(argv)
    if args.interface_md:
        print(interface_markdown(), end="")
        return
    path = build(args.dest, args.screen, args.tables, args.default_table)
    print(f"built {path} ({path.stat().st_size / 1e3:.0f} kB); fmpy validate_fmu: no problems")


if __name__ == "__main__":
    main()
