"""The library's and the FMU's stepping tests again on the Python path: kernel.py run as
Python (``VIBSCREEN_NATIVE=0``), as a host whose Python cannot load the compiled kernel
runs it. The compiled path is what the rest of the suite runs; this runs the FMU, the
stepping, the stroke window and the plan tests on the other, in a process of their own."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_TESTS = ["tests/test_fmu.py", "tests/test_fmu_plan.py", "tests/test_stroke_window.py",
          "tests/test_integrators.py", "tests/test_response.py", "tests/test_fmi_status.py"]


def test_the_stepping_and_fmu_tests_pass_on_the_python_path():
    env = {**os.environ, "VIBSCREEN_NATIVE": "0"}
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          "-x", *_TESTS], cwd=ROOT, capture_output=True, text=True,
                         timeout=1800, env=env)
    tail = "\n".join(run.stdout.splitlines()[-30:])
    assert run.returncode == 0, tail + run.stderr[-2000:]
    summary = [line for line in run.stdout.splitlines() if " passed" in line]
    print(f"on the Python path: {summary[-1] if summary else tail}")
