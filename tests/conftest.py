from pathlib import Path

import numpy as np
import pytest

REFERENCE_DIR = Path(__file__).resolve().parent / "reference"


def read_reference(name: str):
    """(columns dict, header lines) of a committed reference trace."""
    path = REFERENCE_DIR / f"{name}.csv"
    header = [line[2:].rstrip("\n") for line in path.open() if line.startswith("# ")]
    names = header[-1].split(",")
    data = np.loadtxt(path, delimiter=",")
    return {n: data[:, i] for i, n in enumerate(names)}, header


@pytest.fixture(scope="session")
def reference():
    return read_reference
