"""Measure what a reduction changes: the same statistics of two runs over one time span.

``python -m vibscreen.dem.compare RUN_A RUN_B T0 T1`` prints, for whole excitation periods
inside [T0, T1] of each run: ore mass on the decks, mean vertical force against the ore's
weight, the 1X..4X amplitudes of the vertical force and the mean moment (DEM frame, slice).
The runs need not be finished (their segments are read as far as they got).
"""
from __future__ import annotations

import json
import sys

import numpy as np

from .run_folder import read_run
from .spectra import spectrum_multiples, weight_check


def span_stats(run_dir: str, t0_s: float, t1_s: float, frequency_hz: float = 15.75,
               g: float = 9.81) -> dict:
    data = read_run(run_dir)
    period = 1.0 / frequency_hz
    h = data.nout * data.dt_s
    spp = int(round(period / h))
    if abs(spp * h - period) > 1e-9 * period:
        raise ValueError(f"{run_dir}: output interval {h} s does not divide the period {period} s")
    start = data.t_center_s - 0.5 * h                 # start of each sample's interval
    k0 = int(np.ceil(t0_s / period - 1e-9))
    k1 = int(np.floor(t1_s / period + 1e-9))
    if k1 <= k0:
        raise ValueError(f"no whole period between {t0_s} and {t1_s} s")
    sel = (start >= k0 * period - 0.25 * h) & (start < k1 * period - 0.25 * h)
    n = int(sel.sum())
    if n != (k1 - k0) * spp:
        raise ValueError(f"{run_dir}: {n} samples in periods {k0}..{k1}, expected "
                         f"{(k1 - k0) * spp} (has the run reached {t1_s} s?)")
    fy, mass, mz = data.fy_dem_n[sel], data.ore_mass_kg[sel], data.mz_dem_nm[sel]
    spec = spectrum_multiples(fy, spp, orders=(0.5, 1, 2, 3, 4))
    return dict(run=run_dir, periods=[k0, k1], dt_s=data.dt_s,
                particles_mean=float(data.n_particles[sel].mean()),
                ore_mass_kg=float(mass.mean()), weight=weight_check(fy, mass, g),
                Fy_amplitudes_N={k: v for k, v in spec.items() if k.endswith("X")},
                Mz_mean_Nm=float(mz.mean()))


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 4:
        print(__doc__, file=sys.stderr)
        return 2
    a, b, t0, t1 = argv[0], argv[1], float(argv[2]), float(argv[3])
    print(json.dumps([span_stats(a, t0, t1), span_stats(b, t0, t1)], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
