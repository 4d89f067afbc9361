"""Write the reference traces under tests/reference/ with scipy's solve_ivp.

The equations of motion are written here a second time, from the model page
(docs/model.md), without the library's model or integrators: the support points
are placed with the rotation matrix, their velocities and the generalised forces follow
from the Jacobian of the point positions (virtual work). Only parameter VALUES come from
the library (reference screen, Table 4 load via equations 2a-2g, tested separately).

Run: python tests/reference/make_reference.py   (about a minute)
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import scipy
from scipy.integrate import solve_ivp

from vibscreen.loading import TABLE4_ORE, loaded_screen
from vibscreen.parameters import reference_empty_screen

HERE = Path(__file__).resolve().parent
RTOL, ATOL = 1e-12, 1e-15
METHOD = "DOP853"
OUTPUT_DT = 1e-3

# Start-up run: the unbalanced mass is run up linearly from rest to the nominal speed.
STARTUP_RAMP_S = 4.0
STARTUP_END_S = 5.0


def geometry(p):
    t = np.array([math.cos(p.beta), math.sin(p.beta)])
    n = np.array([-math.sin(p.beta), math.cos(p.beta)])
    r = {"A": -p.a * t - p.h * n, "B": p.b * t - p.h * n}
    k = {"A": (p.K_ax, p.K_ay), "B": (p.K_bx, p.K_by)}
    c = {"A": (p.C_ax, p.C_ay), "B": (p.C_bx, p.C_by)}
    return r, k, c


def point_kinematics(r, q, v, linear):
    """Displacement and velocity of a body point with lever arm r, and its Jacobian."""
    th = q[2]
    if linear:
        rot_r = r                                  # small rotation: R ~ I + theta J
        u = q[:2] + q[2] * np.array([-r[1], r[0]])
    else:
        rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        rot_r = rot @ r
        u = q[:2] + rot_r - r
    jac = np.array([[1.0, 0.0, -rot_r[1]], [0.0, 1.0, rot_r[0]]])   # d(point)/dq
    w = jac @ v
    return u, w, jac


def rhs_factory(p, linear, exciter):
    r, k, c = geometry(p)
    mass = np.array([p.M, p.M, p.I])

    def rhs(t, z):
        q, v, phase = z[0:3], z[3:6], z[6]
        gen = np.zeros(3)
        for name in ("A", "B"):
            u, w, jac = point_kinematics(r[name], q, v, linear)
            f = -np.array(k[name]) * u - np.array(c[name]) * w
            gen += jac.T @ f      # virtual work: delta W = f . (d point / d q) delta q
        F_t, speed = exciter(t, phase)
        ang = p.alpha + p.beta + (0.0 if linear else q[2])
        gen += F_t * np.array([math.cos(ang), math.sin(ang), -p.p * math.cos(p.alpha)])
        return np.concatenate((v, gen / mass, [speed]))

    return rhs


def constant_speed(p):
    def exciter(t, phase):
        return p.F * math.sin(p.omega * t), p.omega
    return exciter


def run_up(p, ramp_s):
    m_e = p.F / p.omega ** 2

    def exciter(t, phase):
        speed = p.omega * min(t / ramp_s, 1.0)
        return m_e * speed * speed * math.sin(phase), speed
    return exciter


def write_trace(name, description, p, linear, exciter, t_end):
    t_eval = np.arange(0.0, t_end + 0.5 * OUTPUT_DT, OUTPUT_DT)
    start = time.perf_counter()
    sol = solve_ivp(rhs_factory(p, linear, exciter), (0.0, t_end), np.zeros(7), method=METHOD,
                    t_eval=t_eval, rtol=RTOL, atol=ATOL)
    if not sol.success:
        raise RuntimeError(f"{name}: solve_ivp failed: {sol.message}")
    wall = time.perf_counter() - start
    r, _, _ = geometry(p)
    cols = [sol.t, *sol.y[0:6]]
    for pt in ("A", "B"):
        u = np.array([point_kinematics(r[pt], sol.y[0:3, i], sol.y[3:6, i], linear)[0]
                      for i in range(sol.t.size)])
        cols += [u[:, 0], u[:, 1]]
    cols.append(sol.y[6])
    data = np.column_stack(cols)
    header = [
        f"reference trace: {description}",
        f"written by tests/reference/make_reference.py with scipy {scipy.__version__}, numpy {np.__version__}",
        f"solve_ivp method={METHOD} rtol={RTOL:g} atol={ATOL:g}, {sol.nfev} evaluations, {wall:.1f} s",
        f"model={'linear (consistent)' if linear else 'nonlinear (exact rotation)'}; start at rest at "
        f"static equilibrium; output every {OUTPUT_DT:g} s",
        "parameters: " + ", ".join(f"{k}={getattr(p, k)!r}" for k in p.__dataclass_fields__),
        "units: SI (m, rad, m/s, rad/s); A.* and B.* are support point displacements",
        "t,x,y,theta,v_x,v_y,v_theta,A.x,A.y,B.x,B.y,exciter_phase",
    ]
    path = HERE / f"{name}.csv"
    tmp = path.with_suffix(".csv.tmp")
    np.savetxt(tmp, data, delimiter=",", fmt="%.17g", header="\n".join(header), comments="# ")
    tmp.replace(path)
    print(f"{path.name}: {data.shape[0]} rows, {wall:.1f} s")


def main():
    empty = reference_empty_screen()
    loaded = loaded_screen(empty, TABLE4_ORE)
    write_trace("empty_linear", "empty screen, linear model, constant speed F sin(Omega t) from rest",
                empty, True, constant_speed(empty), 1.0)
    write_trace("case1_linear", "Case 1 (Table 4 ore with the screen), linear model, constant speed from rest",
                loaded, True, constant_speed(loaded), 1.0)
    write_trace("case1_nonlinear_startup",
                f"Case 1, nonlinear model, unbalanced mass m_u e = F/Omega^2 run up linearly from 0 to "
                f"Omega over {STARTUP_RAMP_S:g} s, then held",
                loaded, False, run_up(loaded, STARTUP_RAMP_S), STARTUP_END_S)


if __name__ == "__main__":
    sys.exit(main())
