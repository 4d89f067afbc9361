"""The library's compiled one-step path: vibscreen/kernel.py compiled by Cython (a build
requirement; everything else is in pyproject.toml). Optional: without a C compiler the
library runs the same file as Python (vibscreen/native.py says which runs)."""
from setuptools import Extension, setup

try:
    from Cython.Build import cythonize
except ImportError:          # no Cython where setup.py runs: the kernel runs as Python
    cythonize = None

# no fused multiply-adds: compiled and Python runs give the same rows bitwise
KERNEL = Extension("vibscreen.kernel", ["fmu_src/vibscreen/kernel.py"], optional=True,
                   extra_compile_args=["-ffp-contract=off"])

setup(ext_modules=cythonize([KERNEL], language_level=3, quiet=True) if cythonize else [])
