"""Build dist/VibratingScreen.fmu (FMI 2.0 co-simulation) and prove it valid.

    python build_fmu.py [--dest DIR]

1. pythonfmu 0.7 packs fmu_src/VibratingScreen.py, the vibscreen library (Python sources
   only) and the DEM tables of dem_tables/ (each table folder, not the run configs) as
   resources, with canGetAndSetFMUstate and canSerializeFMUstate.
2. modelDescription.xml is completed where pythonfmu leaves gaps (fmi-tooling-notes.md):
   UnitDefinitions with display units (mm, deg, kN, Hz, ...), unit / displayUnit / min /
   max / description on the variables from the slave's INTERFACE table (whose screen
   values come from vibscreen.parameters.field_info), and InitialUnknowns.
3. fmpy.validation.validate_fmu must report no problem, else the build fails (exit 1).
"""
from __future__ import annotations

import argparse
import math
import os
import shutil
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


def _stage(stage: Path) -> list[Path]:
    """Copy what the FMU needs at run time into stage/; return the project files."""
    lib = stage / "vibscreen"
    shutil.copytree(SRC / "vibscreen", lib,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
    files = [lib]
    tables = [d for d in sorted(TABLES.iterdir()) if d.is_dir() and d.name != "configs"] \
        if TABLES.is_dir() else []
    if tables:
        dest = stage / "dem_tables"
        dest.mkdir()
        for d in tables:
            shutil.copytree(d, dest / d.name, ignore=shutil.ignore_patterns("__pycache__"))
        files.append(dest)
    return files


def _fmt(x: float) -> str:
    return repr(float(x))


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


def build(dest: Path = ROOT / "dist") -> Path:
    """Build, complete and validate the FMU; return its path. Raises SystemExit on problems."""
    sys.path.insert(0, str(SRC))
    import VibratingScreen  # noqa: E402 - the slave's INTERFACE table
    return build_slave(SLAVE, VibratingScreen.INTERFACE, dest, stage=_stage,
                       canGetAndSetFMUstate=True, canSerializeFMUstate=True)


def build_slave(slave: Path, interface, dest: Path, stage=None, **capabilities) -> Path:
    """Build any pythonfmu slave whose variables an INTERFACE table describes (the screen's
    or the plant examples'), complete its modelDescription, validate it and install it at
    dest/<slave name>.fmu. ``stage(folder)`` copies extra run-time files and returns them."""
    from pythonfmu.builder import FmuBuilder
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    name = Path(slave).stem
    with tempfile.TemporaryDirectory(prefix=f"{name}_fmu_") as tmp:
        tmp = Path(tmp)
        stage_dir = tmp / "stage"
        stage_dir.mkdir()
        project_files = stage(stage_dir) if stage is not None else []
        raw = FmuBuilder.build_FMU(slave, dest=tmp / "raw", project_files=project_files,
                                   canHandleVariableCommunicationStepSize=True,
                                   canInterpolateInputs=False, **capabilities)
        # Completed and validated in the temporary folder, then moved into place: a failed
        # build leaves the previous FMU (or none), never a half-written or invalid one.
        staged = tmp / f"{name}.fmu"
        with zipfile.ZipFile(raw) as zin, zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                data = zin.read(item.filename)
                if item.filename == "modelDescription.xml":
                    data = complete_model_description(data, interface)
                zout.writestr(item, data)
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
    parser.add_argument("--interface-md", action="store_true",
                        help="print the variable table as Markdown instead of building")
    args = parser.parse_args(argv)
    if args.interface_md:
        print(interface_markdown(), end="")
        return
    path = build(args.dest)
    print(f"built {path} ({path.stat().st_size / 1e3:.0f} kB); fmpy validate_fmu: no problems")


if __name__ == "__main__":
    main()
