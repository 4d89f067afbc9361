"""OpenBLAS held to the calling thread while a plan's small matrix products run."""
from __future__ import annotations

__all__ = ["single_threaded_blas"]


class _SingleThreadedBlas:
    """Run OpenBLAS on the calling thread only, for the duration of a ``with`` block.

    The plan's matrix products are small (at most a few hundred by a few hundred); on a
    machine with few cores OpenBLAS's worker threads spin and compete with the importer's
    and pythonfmu's threads, and such products run many times slower on them than on one
    thread. The previous thread count is restored on exit, so the host's own numpy work is
    unaffected outside the block. Where numpy's OpenBLAS cannot be found (another BLAS,
    another platform) this does nothing. threadpoolctl does the same job but scans the
    loaded libraries at every switch (a cached controller still costs many times this
    switch), and would be one more package every host's Python must carry (docs/fmu.md,
    "Speed", has the measurements).
    """

    _get = _set = None
    _looked = False

    @classmethod
    def _find(cls):
        cls._looked = True
        try:
            import ctypes
            with open("/proc/self/maps") as maps:
                paths = {line.split()[-1] for line in maps
                         if "openblas" in line and line.rstrip().endswith(".so")}
            for path in sorted(paths):
                lib = ctypes.CDLL(path)
                for prefix in ("scipy_openblas", "openblas"):
                    for suffix in ("64_", ""):
                        get = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                        set_ = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                        if get is not None and set_ is not None:
                            get.restype = ctypes.c_int
                            set_.argtypes = [ctypes.c_int]
                            cls._get, cls._set = get, set_
                            return
        except OSError:
            pass

    def __enter__(self):
        if not self._looked:
            self._find()
        self._previous = self._get() if self._get is not None else None
        if self._previous is not None and self._previous != 1:
            self._set(1)
        return self

    def __exit__(self, *exc):
        if self._previous is not None and self._previous != 1:
            self._set(self._previous)
        return False


def single_threaded_blas() -> _SingleThreadedBlas:
    """A ``with`` block in which OpenBLAS runs on the calling thread only."""
    return _SingleThreadedBlas()
