"""A screen described once, in the terms of a datasheet: from it the FMU's parameters and the
DEM configuration of its decks.

    python -m vibscreen.screen_file SCREEN.toml OUT_DIR

writes OUT_DIR/fmu_parameters.json (the FMU's start values, with every derived value and
every estimate listed beside them) and OUT_DIR/dem_config.toml (the LIGGGHTS configuration
of a slice of its decks: DEM-frame geometry, the slice's width and feed, the deck motion
in the tables' convention), and prints what was derived. ``examples/screens/reference.toml`` is the
paper's screen; it gives the FMU's defaults and the production DEM configuration.

A screen file (TOML; SI units unless a key's suffix says otherwise):

[screen]    name
[body]      mass_kg; inertia_kg_m2 (about the cm; if absent, estimated as a box of the
            decks' length and body_height_m: M (L^2 + H^2) / 12)
[geometry]  slope_deg (of the support line AB and the decks, rising from A, the discharge
            end, to B, the feed end); cm_to_support_a_m, cm_to_support_b_m (along AB from
            the foot of the cm); cm_height_above_supports_m (normal to AB);
            support_b_to_feed_end_m, support_a_to_discharge_end_m
[exciter]   frequency_hz or speed_rpm; direction_deg (of the force, from AB);
            moment_arm_m (the cm's distance from the force's line of action); and one of
            force_n, unbalance_kg_m, or stroke_mm with stroke_at ("cm", "A" or "B": the
            empty screen's steady stroke there sets the force)
[supports.A], [supports.B]
            springs (how many at that end), vertical_rate_n_per_m and
            horizontal_rate_n_per_m (of one spring); vertical_damping_n_s_per_m and
            horizontal_damping_n_s_per_m (of the end), or damping_ratio (C = 2 zeta
            sqrt(K m), m the body's share that end carries)
[decks]     width_m, module_length_m, thickness_m (both decks have them, and the
            geometry's slope: the DEM set-up builds both alike); [decks.upper],
            [decks.lower]: cm_to_deck_m (normal to the deck), slot_length_mm,
            slot_width_mm, open_area_percent
[feed]      rate_t_per_h (all classes, full machine), diameters_mm, mass_percent;
            inlet_speed_m_s (how fast it leaves the chute, down; default 1 m/s)
[dem]       optional: slice_width_m (default one module), upper_deck_height_m (DEM frame,
            at the feed end), chute_height_m, cm_dem_m ([x, y], default from the
            geometry), materials and contact (default: the paper's Table 1), motion (the
            deck motion in the tables' form, default: the model's steady motion of the
            empty screen), simulated_time_s
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import tomllib
from pathlib import Path

from .files import toml_value, write_text_atomically
from .parameters import DeckGeometry, paper_names_of_screen, screen_from_paper_names

__all__ = ["ScreenFileError", "load_screen_file", "fmu_parameters", "dem_config_text", "main"]

G = 9.81


class ScreenFileError(ValueError):
    """A screen file that cannot describe a screen; the message names the key."""


def _get(table: dict, key: str, where: str, default=None, positive=False):
    if key not in table:
        if default is not None:
            return default
        raise ScreenFileError(f"[{where}] {key} is missing")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScreenFileError(f"[{where}] {key} = {value!r} is invalid: expected a finite number")
    if positive and not value > 0:
        raise ScreenFileError(f"[{where}] {key} = {value!r} is invalid: expected a number > 0")
    return float(value)


# The keys each section takes (sub-tables of [dem] pass through to the DEM configuration,
# which checks them): a key outside these is a typo or a value this file cannot express,
# never ignored.
_SUPPORT_KEYS = ("springs", "vertical_rate_n_per_m", "horizontal_rate_n_per_m",
                 "vertical_damping_n_s_per_m", "horizontal_damping_n_s_per_m", "damping_ratio")
_DECK_KEYS = ("cm_to_deck_m", "slot_length_mm", "slot_width_mm", "open_area_percent")
KNOWN_KEYS = {
    "screen": ("name", "description"),
    "body": ("mass_kg", "inertia_kg_m2", "body_height_m"),
    "geometry": ("slope_deg", "cm_to_support_a_m", "cm_to_support_b_m",
                 "cm_height_above_supports_m", "support_b_to_feed_end_m",
                 "support_a_to_discharge_end_m"),
    "exciter": ("frequency_hz", "speed_rpm", "direction_deg", "moment_arm_m", "force_n",
                "unbalance_kg_m", "stroke_mm", "stroke_at"),
    "supports": ("A", "B"), "supports.A": _SUPPORT_KEYS, "supports.B": _SUPPORT_KEYS,
    "decks": ("width_m", "module_length_m", "thickness_m", "upper", "lower"),
    "decks.upper": _DECK_KEYS, "decks.lower": _DECK_KEYS,
    "feed": ("rate_t_per_h", "diameters_mm", "mass_percent", "inlet_speed_m_s"),
    "dem": ("slice_width_m", "upper_deck_height_m", "lower_deck_height_m", "chute_height_m",
            "cm_dem_m", "min_diameter_mm", "materials", "contact", "motion", "simulated_time_s"),
}
# what one deck cannot have on its own: the DEM set-up builds both decks with one slope,
# one module length and one thickness
_SHARED_BY_THE_DECKS = {"slope_deg": "[geometry] slope_deg", "module_length_m":
                        "[decks] module_length_m", "thickness_m": "[decks] thickness_m",
                        "width_m": "[decks] width_m"}


def _check_keys(raw: dict, path: Path) -> None:
    for section, known in KNOWN_KEYS.items():
        table = raw
        for part in section.split("."):
            table = table.get(part, {}) if isinstance(table, dict) else {}
        if not isinstance(table, dict):
            raise ScreenFileError(f"{path}: [{section}] is {table!r}: expected a table")
        for key in table:
            if key in known:
                continue
            if section.startswith("decks.") and key in _SHARED_BY_THE_DECKS:
                raise ScreenFileError(
                    f"{path}: [{section}] {key} = {table[key]!r}: a deck cannot have its own "
                    f"{key}; both decks take {_SHARED_BY_THE_DECKS[key]} (the DEM set-up builds "
                    "them with one slope, module length, thickness and width)")
            raise ScreenFileError(f"{path}: [{section}] {key} is not a key of this section: "
                                  f"expected one of {', '.join(known)}")


def load_screen_file(path: str | Path) -> dict:
    """The screen file as a dict, with a clear error naming a missing section."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise ScreenFileError(f"{path}: not a readable TOML file ({e})") from None
    for section in ("screen", "body", "geometry", "exciter", "supports", "decks", "feed"):
        if section not in raw:
            raise ScreenFileError(f"{path}: section [{section}] is missing")
    for end in ("A", "B"):
        if end not in raw["supports"]:
            raise ScreenFileError(f"{path}: section [supports.{end}] is missing")
    _check_keys(raw, path)
    raw["_path"] = str(path)
    return raw


def _deck_length(raw: dict) -> float:
    g = raw["geometry"]
    return (_get(g, "support_b_to_feed_end_m", "geometry") + _get(g, "cm_to_support_b_m", "geometry")
            + _get(g, "cm_to_support_a_m", "geometry") + _get(g, "support_a_to_discharge_end_m", "geometry"))


def fmu_parameters(raw: dict) -> tuple[dict, list[str]]:
    """(the FMU's parameter values, the derivations and estimates in words)."""
    from .model import ScreenModel
    from .orbit import stroke
    from .parameters import ScreenParameters
    from .steady_state import periodic_steady_state
    notes = []
    body, geo, exc = raw["body"], raw["geometry"], raw["exciter"]
    M = _get(body, "mass_kg", "body", positive=True)
    a = _get(geo, "cm_to_support_a_m", "geometry")
    b = _get(geo, "cm_to_support_b_m", "geometry")
    if not a + b > 0:
        raise ScreenFileError(f"[geometry] cm_to_support_a_m + cm_to_support_b_m = {a + b!r}: "
                              "expected the supports apart (a positive sum)")
    length = _deck_length(raw)
    if "inertia_kg_m2" in body:
        inertia = _get(body, "inertia_kg_m2", "body", positive=True)
    else:
        height = _get(body, "body_height_m", "body", positive=True)
        inertia = M * (length ** 2 + height ** 2) / 12.0
        notes.append(f"I_em = {inertia:.6g} kg m2: estimated, a uniform box of the decks' "
                     f"length {length:.4g} m and the body's height {height:.4g} m, "
                     "M (L^2 + H^2) / 12")
    if "frequency_hz" in exc:
        f = _get(exc, "frequency_hz", "exciter", positive=True)
    else:
        f = _get(exc, "speed_rpm", "exciter", positive=True) / 60.0
        notes.append(f"f = {f:.6g} Hz from speed_rpm = {exc['speed_rpm']!r}")
    values = dict(
        f=f, alpha=math.radians(_get(exc, "direction_deg", "exciter")),
        beta=math.radians(_get(geo, "slope_deg", "geometry")),
        M_em=M, I_em=inertia, h_em=_get(geo, "cm_height_above_supports_m", "geometry"),
        a_em=a, b_em=b, p_em=_get(exc, "moment_arm_m", "exciter"),
        c=_get(geo, "support_b_to_feed_end_m", "geometry"),
        d=_get(geo, "support_a_to_discharge_end_m", "geometry"))
    share = {"A": b / (a + b), "B": a / (a + b)}      # the body's weight each end carries
    for end in ("A", "B"):
        s = raw["supports"][end]
        where = f"supports.{end}"
        n = _get(s, "springs", where, positive=True)
        low = end.lower()
        for axis, rate in (("y", "vertical_rate_n_per_m"), ("x", "horizontal_rate_n_per_m")):
            K = n * _get(s, rate, where, positive=True)
            values[f"K_{low}{axis}"] = K
            if n != 1:
                notes.append(f"K_{low}{axis} = {K:.6g} N/m: {n:g} springs of "
                             f"{s[rate]!r} N/m at {end}")
            key = ("vertical" if axis == "y" else "horizontal") + "_damping_n_s_per_m"
            if key in s:
                values[f"C_{low}{axis}"] = _get(s, key, where)
            else:
                zeta = _get(s, "damping_ratio", where)
                C = 2.0 * zeta * math.sqrt(K * M * share[end])
                values[f"C_{low}{axis}"] = C
                notes.append(f"C_{low}{axis} = {C:.6g} N s/m: from damping_ratio {zeta:g}, "
                             f"2 zeta sqrt(K m) with the body's share at {end}, "
                             f"{M * share[end]:.6g} kg")
    given = [k for k in ("force_n", "unbalance_kg_m", "stroke_mm") if k in exc]
    if len(given) != 1:
        raise ScreenFileError(f"[exciter] gives {given or 'none'} of force_n, unbalance_kg_m "
                              "and stroke_mm: expected exactly one")
    omega = 2.0 * math.pi * f
    if given[0] == "force_n":
        values["F"] = _get(exc, "force_n", "exciter", positive=True)
    elif given[0] == "unbalance_kg_m":
        values["F"] = _get(exc, "unbalance_kg_m", "exciter", positive=True) * omega ** 2
        notes.append(f"F = {values['F']:.6g} N: unbalance {exc['unbalance_kg_m']!r} kg m at "
                     f"{f:g} Hz, m e (2 pi f)^2")
    else:
        target = _get(exc, "stroke_mm", "exciter", positive=True) * 1e-3
        at = exc.get("stroke_at", "cm")
        if at not in ("cm", "A", "B"):
            raise ScreenFileError(f"[exciter] stroke_at = {at!r}: expected 'cm', 'A' or 'B'")
        screen = ScreenParameters(**{k: values[k] for k in ("f", "alpha", "beta")}, F=1.0,
                                  M=M, I=inertia, a=a, b=b, h=values["h_em"], p=values["p_em"],
                                  **{k: values[k] for k in values if k[:2] in ("K_", "C_")})
        model = ScreenModel(screen)
        ss = periodic_steady_state(model, 1.0, omega)
        t = (k / 256 / f for k in range(257))
        q = [ss.q(tk) for tk in t]
        import numpy as np
        q = np.array(q)
        if at == "cm":
            xy = q[:, :2]
        else:
            motion = model.support_motion(q, np.zeros_like(q), False)
            xy = motion[at][0]
        per_newton = stroke(xy)[0]
        values["F"] = float(target / per_newton)
        notes.append(f"F = {values['F']:.6g} N: the empty screen's steady stroke at {at} is "
                     f"{target * 1e3:g} mm at {f:g} Hz (linear model: stroke per N "
                     f"{per_newton:.6g} m)")
    values["m_e"] = 0.0
    notes.append(f"unbalance for exciter 1: F / (2 pi f)^2 = {values['F'] / omega ** 2:.6g} kg m "
                 "(m_e = 0 derives it)")
    ScreenParameters(M=M, I=inertia, a=a, b=b, h=values["h_em"], p=values["p_em"],
                     alpha=values["alpha"], beta=values["beta"], F=values["F"], f=f,
                     **{k: values[k] for k in values if k[:2] in ("K_", "C_")})   # validates
    return values, notes


# The paper's Table 1 materials and the production contact set-up (dem_tables/README.md):
# what a screen file that says nothing of them gets.
_MATERIALS = dict(density_kg_m3=2700.0, wall_density_kg_m3=7800.0, youngs_particle_pa=2.3e7,
                  youngs_wall_pa=5.0e5, poisson=0.3, restitution_pp=0.1, restitution_pw=0.2,
                  friction_pp=0.5, friction_pw=0.545, rolling_friction=0.01, gravity_m_s2=9.81)
_CONTACT = dict(limit_force=True, liggghts_restitution_pw=0.051, liggghts_restitution_pp=0.051)
_RUN = dict(steps_per_period=640, simulated_time_s=100.0, force_output_every_steps=10,
            dump_interval_s=0.25, restart_interval_s=1.0, thermo_every_steps=1280,
            neighbor_skin_m=0.006, seed=32452867)


def _table(name: str, values: dict) -> str:
    return "\n".join([f"[{name}]"] + [f"{k} = {toml_value(v)}" for k, v in values.items()]) + "\n"


def _model_motion(params: dict) -> list:
    """The empty screen's steady cm motion at f in the tables' form: peak-to-peak x, y,
    theta in the DEM frame (x and theta mirrored), phases of cos (deg), the DEM's t = 0
    at the exciter's angle 0."""
    from .dem.motion import steady_harmonic
    from .model import ScreenModel
    screen = screen_from_paper_names(params)
    h = steady_harmonic(ScreenModel(screen), screen.F, screen.omega)
    return [2e3 * h.x_amplitude_m, 2e3 * h.y_amplitude_m, 2.0 * h.theta_amplitude_rad,
            *[math.degrees(p) % 360.0 for p in (h.x_phase_rad, h.y_phase_rad,
                                                h.theta_phase_rad)]]


def dem_config_text(raw: dict, params: dict) -> tuple[str, list[str]]:
    """(the DEM configuration of a slice of the screen's decks, what was derived)."""
    notes = []
    decks, feed = raw["decks"], raw["feed"]
    dem = raw.get("dem", {})
    module = _get(decks, "module_length_m", "decks", positive=True)
    width = _get(decks, "width_m", "decks", positive=True)
    length = _deck_length(raw)
    n_modules = round(length / module)
    if abs(n_modules * module - length) > 1e-6 * length:
        raise ScreenFileError(f"the decks' length {length!r} m is not a whole number of "
                              f"modules of {module!r} m ([decks] module_length_m)")
    slice_width = _get(dem, "slice_width_m", "dem", default=module, positive=True)
    scale = width / slice_width
    beta = params["beta"]
    c, b = params["c"], params["b_em"]
    upper = decks.get("upper", {})
    lower = decks.get("lower", {})
    h_sup = _get(upper, "cm_to_deck_m", "decks.upper")
    h_inf = _get(lower, "cm_to_deck_m", "decks.lower")
    tb, cb = math.tan(beta), math.cos(beta)
    # The DEM frame: x_dem horizontal from the feed end toward the discharge, y up; the decks
    # descend at beta, the cm is cm_to_deck_m above each (normal to it). The cm's x is the
    # foot of the cm on AB from the feed end, as the paper's Table 2 places it.
    if "cm_dem_m" in dem:
        cm_x, cm_y = (float(v) for v in dem["cm_dem_m"])
    else:
        cm_x = (c + b) * cb
        if "upper_deck_height_m" in dem:
            cm_y = _get(dem, "upper_deck_height_m", "dem") - cm_x * tb + h_sup / cb
        else:      # the lower deck's feed end 1 m above the frame's floor
            cm_y = 1.0 - cm_x * tb + h_inf / cb
        notes.append(f"cm in the DEM frame ({cm_x:.6g}, {cm_y:.6g}) m: the foot of the cm on "
                     "AB from the feed end; the decks cm_to_deck_m below it")
    y_sup = _get(dem, "upper_deck_height_m", "dem", default=cm_y + cm_x * tb - h_sup / cb)
    y_inf = _get(dem, "lower_deck_height_m", "dem", default=cm_y + cm_x * tb - h_inf / cb)
    chute = _get(dem, "chute_height_m", "dem", default=y_sup + 0.7)
    geometry = dict(width_m=slice_width, module_length_m=module, n_modules=n_modules,
                    slope_deg=math.degrees(beta), deck_thickness_m=_get(decks, "thickness_m", "decks", positive=True),
                    chute_y_m=chute, feed_x_m=[0.05, 0.60], band_above_upper_m=0.40,
                    side_boundaries="periodic")
    rate = _get(feed, "rate_t_per_h", "feed", positive=True)
    diameters = feed.get("diameters_mm")
    shares = feed.get("mass_percent")
    if not (isinstance(diameters, list) and isinstance(shares, list) and diameters
            and len(diameters) == len(shares)):
        raise ScreenFileError("[feed] diameters_mm and mass_percent: expected two lists of "
                              "one length")
    motion = dem.get("motion")
    if motion is None:
        ptp_x, ptp_y, ptp_t, ph_x, ph_y, ph_t = _model_motion(params)
        motion = dict(source="the model's steady motion of the empty screen at f "
                             "(vibscreen.screen_file)",
                      frequency_hz=params["f"], x_peak_to_peak_mm=ptp_x,
                      y_peak_to_peak_mm=ptp_y, theta_peak_to_peak_rad=ptp_t,
                      phase_x_deg=ph_x, phase_y_deg=ph_y, phase_theta_deg=ph_t)
        notes.append(f"deck motion: the empty screen's steady motion at {params['f']:g} Hz, "
                     f"x {ptp_x:.4g} mm, y {ptp_y:.4g} mm peak-to-peak")
    motion = dict(motion, cm_x_m=cm_x, cm_y_m=cm_y, frame="deck")
    run = dict(_RUN, name=str(raw["screen"].get("name", "screen")),
               simulated_time_s=_get(dem, "simulated_time_s", "dem", default=_RUN["simulated_time_s"],
                                     positive=True))
    feed_slice = rate * slice_width / width
    notes.append(f"slice: {slice_width:g} m of the {width:g} m decks (dem_scale {scale:.6g}), "
                 f"fed {feed_slice:.6g} t/h of the {rate:g} t/h")
    text = "\n".join([
        f"# The DEM configuration of {run['name']!r}, written by vibscreen.screen_file from "
        f"{os.path.basename(raw['_path'])}",
        _table("run", run),
        _table("geometry", geometry),
        _table("geometry.upper", dict(y_feed_m=y_sup,
                                      **{k: _get(upper, k, "decks.upper", positive=True)
                                         for k in ("slot_length_mm", "slot_width_mm", "open_area_percent")})),
        _table("geometry.lower", dict(y_feed_m=y_inf,
                                      **{k: _get(lower, k, "decks.lower", positive=True)
                                         for k in ("slot_length_mm", "slot_width_mm", "open_area_percent")})),
        _table("materials", dict(_MATERIALS, **dem.get("materials", {}))),
        _table("feed", dict(mass_flow_t_per_h=feed_slice, diameters_mm=[float(d) for d in diameters],
                            mass_percent=[float(s) for s in shares],
                            min_diameter_mm=float(dem.get("min_diameter_mm", min(diameters))),
                            inlet_speed_m_s=_get(feed, "inlet_speed_m_s", "feed", default=1.0,
                                                 positive=True))),
        _table("motion", motion),
        _table("contact", dict(_CONTACT, **dem.get("contact", {}))),
        _table("scale", dict(dem_scale=scale)),
        "# the screen the run is for: the post-processing places the ore relative to it\n"
        "# (Case 1's equations 1a-1f) and every table made from the run records it",
        _table("screen", dict(name=run["name"], **paper_names_of_screen(
            screen_from_paper_names(params), DeckGeometry(
                c=params["c"], d=params["d"], h_m_sup=h_sup, h_m_inf=h_inf, y_m_inf=y_inf,
                y_m_sup=y_sup, y_ch=chute)))),
    ])
    return text, notes


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vibscreen.screen_file",
                                description="a screen file -> the FMU's parameters and the "
                                            "DEM configuration of its decks")
    p.add_argument("screen_file")
    p.add_argument("out_dir")
    a = p.parse_args(argv)
    try:
        raw = load_screen_file(a.screen_file)
        params, notes = fmu_parameters(raw)
        config, dem_notes = dem_config_text(raw, params)
        from .dem.config import load_config
        out = Path(a.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=out, prefix=".screen_file_") as tmp:
            staged = Path(tmp) / "dem_config.toml"
            staged.write_text(config, encoding="utf-8")
            load_config(staged)                      # the pipeline takes it, or nothing is written
            write_text_atomically(out / "fmu_parameters.json", json.dumps(
                dict(parameters=params, derived=notes + dem_notes,
                     screen_file=str(a.screen_file)), indent=2) + "\n")
            os.replace(staged, out / "dem_config.toml")
    except (ScreenFileError, ValueError, OSError) as e:
        print(f"screen_file: {e}", file=sys.stderr)
        return 2
    print(f"{out / 'fmu_parameters.json'}: {len(params)} FMU parameters")
    print(f"{out / 'dem_config.toml'}: the DEM configuration of a slice of the decks")
    for line in notes + dem_notes:
        print(f"  {line}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
