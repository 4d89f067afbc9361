"""Build the plant examples' FMUs (and the screen's) into one folder, each validated.

    python examples/plant/build_plant.py [DEST]      (default: dist/)
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
PLANT_SLAVES = ("ExciterMotor", "Feeder", "Crusher")


def _stage_interface(folder: Path) -> list[Path]:
    # the variable-table format travels as a module of its own, not as part of vibscreen:
    # a partial vibscreen package in a plant FMU could shadow the screen FMU's
    shutil.copy(HERE / "plant_interface.py", folder / "plant_interface.py")
    shutil.copy(ROOT / "fmu_src" / "vibscreen" / "fmi_variables.py", folder / "fmi_variables.py")
    return [folder / "plant_interface.py", folder / "fmi_variables.py"]


def build_plant(dest: Path = ROOT / "dist", with_screen: bool = True) -> dict[str, Path]:
    """{model name: FMU path} for the plant slaves (and VibratingScreen)."""
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(HERE))
    import importlib

    import build_fmu
    out = {}
    for name in PLANT_SLAVES:
        module = importlib.import_module(name)
        out[name] = build_fmu.build_slave(HERE / f"{name}.py", module.INTERFACE, dest,
                                          stage=_stage_interface)
    if with_screen:
        out["VibratingScreen"] = build_fmu.build(dest)
    return out


if __name__ == "__main__":
    for name, path in build_plant(Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "dist").items():
        print(f"{name}: {path} (validated)")
