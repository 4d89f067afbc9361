"""The Python version the project promises is one its code runs on (issue 14, item 11).

README and pyproject.toml promised Python 3.10+, but vibscreen.dem.config imports tomllib,
which only 3.11 has, so on 3.10 the DEM pipeline and its tests failed at import. The
promise is now what CI tests (3.11); these tests hold every source to it: no syntax newer
than the promise, no unguarded import of a standard module newer than the promise, and
README saying what pyproject says.
"""
from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Standard modules newer than some Python 3 we might promise: name -> first version.
NEW_STDLIB = {"tomllib": (3, 11), "graphlib": (3, 9), "zoneinfo": (3, 9)}


def promised_minimum() -> tuple[int, int]:
    text = (ROOT / "pyproject.toml").read_text()
    m = re.search(r'^requires-python\s*=\s*">=\s*(\d+)\.(\d+)"', text, re.MULTILINE)
    assert m, "pyproject.toml has no requires-python = \">=X.Y\""
    return int(m.group(1)), int(m.group(2))


def sources():
    for folder in ("fmu_src", "examples", "tests", "bench"):
        yield from sorted((ROOT / folder).rglob("*.py"))
    yield ROOT / "build_fmu.py"


def _guarded(tree: ast.AST) -> set[int]:
    """Line numbers of imports inside a try that catches ImportError (a fallback)."""
    lines = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Try) and any(
                h.type is None or any(isinstance(n, ast.Name) and n.id in
                                      ("ImportError", "ModuleNotFoundError", "Exception")
                                      for n in ast.walk(h.type))
                for h in node.handlers):
            for inner in node.body:
                lines |= {n.lineno for n in ast.walk(inner) if hasattr(n, "lineno")}
    return lines


def test_readme_promises_what_pyproject_requires():
    major, minor = promised_minimum()
    readme = (ROOT / "README.md").read_text()
    promised = re.findall(r"Python (\d+)\.(\d+)\+", readme)
    assert promised, "README does not say which Python it needs"
    assert {(int(a), int(b)) for a, b in promised} == {(major, minor)}, promised
    assert sys.version_info[:2] >= (major, minor), \
        f"the tests run on {sys.version_info[:2]}, below the promised {major}.{minor}"


def test_no_source_needs_a_newer_python_than_promised():
    minimum = promised_minimum()
    problems = []
    for path in sources():
        text = path.read_text(encoding="utf-8")
        rel = path.relative_to(ROOT)
        try:
            tree = ast.parse(text, filename=str(rel), feature_version=minimum)
        except SyntaxError as e:
            problems.append(f"{rel}:{e.lineno}: syntax newer than Python "
                            f"{minimum[0]}.{minimum[1]}: {e.msg}")
            continue
        guarded = _guarded(tree)
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module.split(".")[0]]
            for name in names:
                needs = NEW_STDLIB.get(name)
                if needs and needs > minimum and node.lineno not in guarded:
                    problems.append(f"{rel}:{node.lineno}: imports {name} (Python "
                                    f"{needs[0]}.{needs[1]}+) without a fallback, but "
                                    f"pyproject promises Python {minimum[0]}.{minimum[1]}+")
    assert not problems, "\n".join(problems)
    print(f"every source parses as Python {minimum[0]}.{minimum[1]} and imports no newer "
          "standard module unguarded")
