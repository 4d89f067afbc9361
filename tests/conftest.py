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


# What the tests measured (their printed lines) is shown at the end of every run, CI's
# included, so that the numbers behind the assertions can be read without -s.
_MEASURED = []


def pytest_runtest_logreport(report):
    if report.when == "call" and report.passed and report.capstdout.strip():
        _MEASURED.append((report.nodeid, report.capstdout.strip()))


def pytest_terminal_summary(terminalreporter):
    if not _MEASURED:
        return
    terminalreporter.section("measured values (printed by the tests)")
    for nodeid, text in _MEASURED:
        terminalreporter.write_line(nodeid)
        for line in text.splitlines():
            terminalreporter.write_line("    " + line)
