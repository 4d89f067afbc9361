"""The library's compiled one-step path (vibscreen._native); everything else is in
pyproject.toml. Optional: without a C compiler the library runs its Python code
(vibscreen/native.py says which is in use)."""
from setuptools import Extension, setup

setup(ext_modules=[Extension(
    "vibscreen._native", ["fmu_src/vibscreen/_native.c"], optional=True,
    # no fused multiply-adds: the compiled substeps give the Python code's rows bitwise
    extra_compile_args=["-std=c99", "-ffp-contract=off"])])
