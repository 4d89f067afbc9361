"""Work-precision charts: error of what users read against CPU time, one line per method.

Every method is used as the FMU uses its integrator: advanced one communication step
(H = 1 ms) at a time, inputs held. CPU time is the median of REPEATS runs in one process.

Scenes:
  case1    linear model, Case 1 (Table 4), 2 s from the periodic steady state; reference:
           the closed-form steady state. Errors at support A over the last period: stroke,
           direction, theta amplitude, peak-to-peak vertical support force.
  startup  nonlinear model, Case 1, unbalanced mass run up from rest to 15.75 Hz in 4 s
           and held to 5 s (through the support resonances); reference: the committed
           solve_ivp trace at rtol 1e-12 (tests/reference/case1_nonlinear_startup.csv).
           Errors over the whole run, each relative to its peak: support A displacement,
           theta, vertical force at A.
  case2    linear model, empty screen with the shipped DEM table's force replayed by
           exciter phase, 2 s from the steady state; reference: solve_ivp DOP853 at rtol
           1e-12 on the same interpolated force (max step = the table's interval).
           Errors as in case1, against the reference's last period.

    python bench/work_precision.py [case1|startup|case2|all]
        -> docs/work_precision_<scene>.png and .csv, and a ratio line per scene
"""
from __future__ import annotations

import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from vibscreen import TABLE4_ORE, Integrator, Load, Scheme, ScreenModel, loaded_screen, reference_empty_screen
from vibscreen import orbit
from vibscreen.excitation import SpeedProfile, UnbalancedMassExciter
from vibscreen.steady_state import periodic_steady_state

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
H = 1e-3
REPEATS = 3
NEWMARK_SCHEMES = (Scheme.average_acceleration(), Scheme.linear_acceleration(), Scheme.hht(0.8),
                   Scheme.generalized_alpha(0.8))
H_MAX = (1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5)
SCIPY = (("RK45", (1e-3, 1e-5, 1e-7, 1e-9)), ("DOP853", (1e-3, 1e-5, 1e-7, 1e-9)),
         ("LSODA", (1e-3, 1e-5, 1e-7, 1e-9)), ("Radau", (1e-3, 1e-5, 1e-7)))
DEFAULT_H_MAX = 5e-4          # the FMU's default h_max
SAMPLES_PER_STEP = 8          # dense samples per communication step for scipy's records


class Scene:
    """A model, a load (``load`` for Newmark; ``exciter_force(t)`` and ``extra_force(t)``
    for scipy), a start (q0, v0), ``record_from`` (s) and ``errors(t, q, v)``."""


def _user_quantities(model, q, v, nonlinear):
    s, ang = orbit.stroke(model.support_motion(q, v, nonlinear)["A"][0])
    F = model.support_forces_on_foundation(q, v, nonlinear)["A"][:, 1]
    return np.array([s, ang, orbit.theta_amplitude(q[:, 2]), orbit.peak_to_peak(F)])


def _periodic_errors(got, exact):
    rel = np.abs(got - exact) / np.abs(exact)
    rel[1] = abs(got[1] - exact[1])           # direction: absolute, rad
    return rel


PERIODIC_ERRORS = ("stroke_rel_err", "direction_abs_err_rad", "theta_amp_rel_err", "force_y_pp_rel_err")


class Case1Scene(Scene):
    name, nonlinear, t_end = "case1", False, 2.0
    error_names = PERIODIC_ERRORS
    fmu_start = dict(ore_mode=1, nonlinear=False, exciter=0, start_steady=True)
    fmu_input = None

    def __init__(self):
        self.p = loaded_screen(reference_empty_screen(), TABLE4_ORE)
        self.model = ScreenModel(self.p)
        self.ss = periodic_steady_state(self.model, self.p.F, self.p.omega)
        self.load = Load(lambda t: self.p.F * np.sin(self.p.omega * t))
        self.q0, self.v0 = self.ss.q(0.0), self.ss.v(0.0)
        self.period = 1.0 / self.p.f
        self.record_from = self.t_end - self.period - 2 * H
        t = np.linspace(0.0, self.period, 4001)
        self.exact = _user_quantities(self.model, self.ss.q(t), self.ss.v(t), False)

    def exciter_force(self, t):
        return self.p.F * math.sin(self.p.omega * t)

    def extra_force(self, t):
        return 0.0

    def errors(self, t, q, v):
        sel = orbit.last_whole_periods(t, self.period)
        return _periodic_errors(_user_quantities(self.model, q[sel], v[sel], False), self.exact)


class StartupScene(Scene):
    name, nonlinear, t_end = "startup", True, 5.0
    error_names = ("support_A_max_err", "theta_max_err", "force_A_y_max_err")
    record_from = 0.0
    fmu_start = dict(ore_mode=1, nonlinear=True, exciter=1, start_steady=False)

    @property
    def fmu_input(self):
        # The FMU holds exciter_speed over a step; fmpy sets the table's value at the step's
        # start. A ramp table shifted by half a step gives each step its midpoint speed,
        # which makes the integrated phase exact for the linear ramp.
        knots = np.array([0.0, 4.0 - 0.5 * H, self.t_end])
        rows = np.empty(3, dtype=[("time", float), ("exciter_speed", float)])
        rows["time"] = knots
        rows["exciter_speed"] = self.exciter.speed(knots + 0.5 * H)
        return rows

    def __init__(self):
        sys.path.insert(0, str(ROOT / "tests"))
        from conftest import read_reference
        self.p = loaded_screen(reference_empty_screen(), TABLE4_ORE)
        self.model = ScreenModel(self.p)
        self.exciter = UnbalancedMassExciter(self.p.unbalance_kg_m, SpeedProfile.ramp(0.0, 4.0, self.p.omega))
        self.load = Load(self.exciter.force)
        self.q0 = self.v0 = np.zeros(3)
        cols, _ = read_reference("case1_nonlinear_startup")
        self.ref_t = cols["t"]
        self.ref = self._quantities(np.column_stack((cols["x"], cols["y"], cols["theta"])),
                                    np.column_stack((cols["v_x"], cols["v_y"], cols["v_theta"])))

    def _quantities(self, q, v):
        uA = self.model.support_motion(q, v, True)["A"][0]
        FA = self.model.support_forces_on_foundation(q, v, True)["A"][:, 1]
        return uA, q[:, 2], FA

    def exciter_force(self, t):
        return float(self.exciter.force(t))

    def extra_force(self, t):
        return 0.0

    def errors(self, t, q, v):
        idx = np.searchsorted(t, self.ref_t[1:] - 1e-9)
        got = self._quantities(q[idx], v[idx])
        out = []
        for g, r in zip(got, self.ref):
            r = r[1:]
            out.append(np.max(np.abs(g - r)) / np.max(np.abs(r)))
        return np.array(out)


class Case2Scene(Case1Scene):
    name = "case2"
    # the table's force alone, as the reference has it: the classes its run left out not
    # carried as mass (the FMU's default since issue 27), no regimes (at speed they are 1)
    fmu_start = dict(ore_mode=2, nonlinear=False, exciter=0, start_steady=True,
                     carry_unsimulated=False, ore_regimes=False)

    def __init__(self):
        self.table, self.table_name = case2_table()
        self.p = reference_empty_screen()
        self.model = ScreenModel(self.p)
        self.period = 1.0 / self.p.f
        self.record_from = self.t_end - self.period - 2 * H
        self.load = Load(lambda t: self.p.F * np.sin(self.p.omega * t), self._table_force)
        mean = np.array(self.table.mean_force())
        self.ss = periodic_steady_state(self.model, self.p.F, self.p.omega, 0.0, mean)
        self.q0, self.v0 = self.ss.q(0.0), self.ss.v(0.0)
        self.exact = self._reference()

    @property
    def fmu_input(self):
        return None

    def _table_force(self, t):
        return np.array([self.table.force_at(float(ti)) for ti in np.atleast_1d(t)])

    def extra_force(self, t):
        return np.array(self.table.force_at(float(t)))

    def _reference(self):
        sol = _scipy_one_call(self, "DOP853", 1e-12, max_step=self.table.sample_interval_s)
        t, q, v = sol
        sel = orbit.last_whole_periods(t, self.period)
        return _user_quantities(self.model, q[sel], v[sel], False)


# The Case 2 scene's forcing: a fixed table, so the chart does not move with the FMU's default
# (the integrators' errors do not depend on which measured bed they replay).
CASE2_TABLE = "production"


def case2_table():
    """The shipped coarse production table."""
    from vibscreen.dem_catalogue import TableNotFound, load_table
    try:
        return load_table(CASE2_TABLE), CASE2_TABLE
    except TableNotFound as e:
        raise SystemExit(f"case2: {e}") from None


def _rhs(scene):
    model = scene.model
    Minv = np.linalg.inv(model.M)
    K, C = model.K, model.C

    if scene.nonlinear:
        def rhs(t, z):
            f_int = model.internal_force(z[:3], z[3:])[0]
            ext = model.exciter_load(z[2], scene.exciter_force(t))
            return np.concatenate((z[3:], Minv @ (np.array(ext) + scene.extra_force(t) - np.array(f_int))))
    else:
        e = model.force_direction

        def rhs(t, z):
            return np.concatenate((z[3:], Minv @ (scene.exciter_force(t) * e + scene.extra_force(t)
                                                  - C @ z[3:] - K @ z[:3])))
    return rhs


def _scipy_one_call(scene, method, rtol, max_step=np.inf):
    t_eval = np.arange(0.0, scene.t_end + 1e-12, H / SAMPLES_PER_STEP)
    sol = solve_ivp(_rhs(scene), (0.0, scene.t_end), np.concatenate((scene.q0, scene.v0)), method=method,
                    rtol=rtol, atol=rtol * 1e-6, t_eval=t_eval, max_step=max_step)
    return sol.t, sol.y[:3].T, sol.y[3:].T


def run_newmark(scene, scheme, h_max):
    integ = Integrator(scene.model, scheme, h_max, nonlinear=scene.nonlinear)
    state = integ.initial_state(0.0, scene.q0, scene.v0, scene.load)
    ts, Zs = [], []
    n_steps = int(round(scene.t_end / H))
    start = time.process_time()
    for _ in range(n_steps):
        if state.t >= scene.record_from:
            state, (t, Z) = integ.advance(state, H, scene.load, record=True)
            ts.append(t)
            Zs.append(Z)
        else:
            state = integ.advance(state, H, scene.load)
    cpu = time.process_time() - start
    Z = np.vstack(Zs)
    return cpu, scene.errors(np.concatenate(ts), Z[:, 0:3], Z[:, 3:6])


def run_scipy(scene, method, rtol):
    rhs = _rhs(scene)
    z = np.concatenate((scene.q0, scene.v0))
    ts, Ys = [], []
    n_steps = int(round(scene.t_end / H))
    start = time.process_time()
    for k in range(n_steps):
        t0 = k * H
        record = t0 >= scene.record_from
        sol = solve_ivp(rhs, (t0, t0 + H), z, method=method, rtol=rtol, atol=rtol * 1e-6,
                        t_eval=np.linspace(t0, t0 + H, SAMPLES_PER_STEP + 1)[1:] if record else None)
        z = sol.y[:, -1]
        if record:
            ts.append(sol.t)
            Ys.append(sol.y.T)
    cpu = time.process_time() - start
    Y = np.vstack(Ys)
    return cpu, scene.errors(np.concatenate(ts), Y[:, 0:3], Y[:, 3:6])


_FMU = {}


def fmu_path():
    """Build the FMU once per run into a temporary folder."""
    if "path" not in _FMU:
        import atexit
        import shutil
        import tempfile
        sys.path.insert(0, str(ROOT))
        import build_fmu
        tmp = Path(tempfile.mkdtemp(prefix="vibscreen_wp_"))
        atexit.register(shutil.rmtree, tmp, True)
        _FMU["path"] = str(build_fmu.build(tmp / "dist"))
    return _FMU["path"]


def with_every_input(table):
    """``table`` with a constant column at its start value for each input of the FMU
    (``fmu_path``) it lacks: fmpy warns of every input missing from a table and leaves it
    at its start value, which the column now gives explicitly (the same run, without the
    warnings)."""
    if table is None:
        return None
    if "inputs" not in _FMU:              # read once: every h_max and repeat asks again
        from fmpy import read_model_description
        _FMU["inputs"] = [v for v in read_model_description(fmu_path()).modelVariables
                          if v.causality == "input"]
    missing = [v for v in _FMU["inputs"] if v.name not in table.dtype.names]
    out = np.empty(len(table), dtype=table.dtype.descr + [(v.name, float) for v in missing])
    for name in table.dtype.names:
        out[name] = table[name]
    for v in missing:
        out[v.name] = float(v.start)
    return out


def run_fmu(scene, h_max):
    """The whole FMU under fmpy at 1 ms communication steps; errors from its outputs."""
    from fmpy import simulate_fmu
    start_values = {**scene.fmu_start, "h_max": h_max}
    if getattr(scene, "table_name", None):
        start_values["dem_table"] = scene.table_name
    table = with_every_input(scene.fmu_input)
    start = time.process_time()
    res = simulate_fmu(fmu_path(), stop_time=scene.t_end, output_interval=H,
                       start_values=start_values, input=table,
                       output=["x", "y", "theta", "v_x", "v_y", "v_theta"],
                       apply_default_start_values=False)
    cpu = time.process_time() - start
    q = np.column_stack((res["x"], res["y"], res["theta"]))
    v = np.column_stack((res["v_x"], res["v_y"], res["v_theta"]))
    return cpu, scene.errors(res["time"], q, v)


def median_run(fn, *args):
    results = [fn(*args) for _ in range(REPEATS)]
    return statistics.median(r[0] for r in results), results[0][1]


def run_scene(scene):
    rows = []
    for scheme in NEWMARK_SCHEMES:
        for h_max in H_MAX:
            cpu, err = median_run(run_newmark, scene, scheme, h_max)
            rows.append((scheme.name, f"h_max={h_max:g}", cpu, *err))
            print(f"  {scheme.name:32s} h_max={h_max:<9g} {cpu:8.4f} s  " + " ".join(f"{e:9.2e}" for e in err),
                  flush=True)
    for h_max in H_MAX:
        cpu, err = median_run(run_fmu, scene, h_max)
        rows.append(("FMU under fmpy (average acceleration)", f"h_max={h_max:g}", cpu, *err))
        print(f"  {'FMU under fmpy':32s} h_max={h_max:<9g} {cpu:8.4f} s  " + " ".join(f"{e:9.2e}" for e in err),
              flush=True)
    for method, rtols in SCIPY:
        for rtol in rtols:
            cpu, err = median_run(run_scipy, scene, method, rtol)
            rows.append((f"scipy {method}", f"rtol={rtol:g}", cpu, *err))
            print(f"  {'scipy ' + method:32s} rtol={rtol:<10g} {cpu:8.4f} s  " + " ".join(f"{e:9.2e}" for e in err),
                  flush=True)
    write_outputs(scene, rows)
    report_ratio(scene, rows)


def write_outputs(scene, rows):
    DOCS.mkdir(exist_ok=True)
    path = DOCS / f"work_precision_{scene.name}.csv"
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w") as fh:
        fh.write(f"# scene {scene.name}: {scene.t_end:g} s, advanced per communication step H = {H:g} s; "
                 f"CPU median of {REPEATS}; see bench/work_precision.py\n")
        fh.write("method,setting,cpu_s," + ",".join(scene.error_names) + "\n")
        for r in rows:
            fh.write(f"{r[0].replace(',', ';')},{r[1]},{r[2]:.6g}," + ",".join(f"{e:.6g}" for e in r[3:]) + "\n")
    tmp.replace(path)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for name in dict.fromkeys(r[0] for r in rows):
        pts = [(r[2], max(r[3], 1e-12)) for r in rows if r[0] == name]
        ax.loglog(*zip(*pts), "o-" if name.startswith("scipy") else "s-", label=name, ms=4)
    ax.axhline(1e-4, color="gray", ls=":", lw=1)
    ax.set_xlabel(f"CPU time for {scene.t_end:g} s simulated in 1 ms communication steps (s)")
    ax.set_ylabel(scene.error_names[0].replace("_", " "))
    ax.set_title(f"Work-precision, scene {scene.name}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(DOCS / f"work_precision_{scene.name}.png", dpi=120)
    plt.close(fig)


def report_ratio(scene, rows, target=1e-4):
    best = {}
    for r in rows:
        if max(r[3:]) <= 10 * target and r[3] <= target:
            best[r[0]] = min(best.get(r[0], math.inf), r[2])
    scipy_rows = [(v, k) for k, v in best.items() if k.startswith("scipy")]
    if not scipy_rows:
        print(f"{scene.name}: no scipy setting reached the target")
        return
    cpu, name = min(scipy_rows)
    for ours_name in (Scheme.average_acceleration().name, "FMU under fmpy (average acceleration)"):
        ours = best.get(ours_name, math.inf)
        print(f"{scene.name}: at {scene.error_names[0]} <= {target:g} (others <= {10 * target:g}): "
              f"{ours_name} {ours:.4f} s, best scipy ({name}) {cpu:.4f} s, ratio {cpu / ours:.1f}")
    defaults = [r for r in rows if r[0].startswith("FMU") and r[1] == f"h_max={DEFAULT_H_MAX:g}"]
    if defaults:
        r = defaults[0]
        print(f"{scene.name}: FMU defaults (h_max = {DEFAULT_H_MAX:g} s): errors "
              + ", ".join(f"{n} {e:.2e}" for n, e in zip(scene.error_names, r[3:]))
              + f"; CPU {r[2]:.4f} s, best scipy at the target / this = {cpu / r[2]:.1f}")


SCENES = {"case1": Case1Scene, "startup": StartupScene, "case2": Case2Scene}


def main(argv):
    names = list(SCENES) if not argv or argv[0] == "all" else argv
    for name in names:
        if name not in SCENES:
            raise SystemExit(f"unknown scene {name!r}; expected one of {sorted(SCENES)} or all")
        print(f"scene {name}:", flush=True)
        run_scene(SCENES[name]())


if __name__ == "__main__":
    main(sys.argv[1:])
