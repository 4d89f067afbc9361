"""The screen FMU's variables as data, and their translation into library objects.

One source for the FMU's names: ``INTERFACE`` (value-reference order; the format of
``fmi_variables``) is what the slave registers and build_fmu.py writes into
modelDescription.xml, with units, ranges and descriptions; ``config_from_parameters``
checks parameter values against the same table and turns them into a SimulationConfig
(the screen's fields take unit, range and description from ``vibscreen.parameters``);
``build_stepper`` gives the Stepper a slave calls. Plain Python: no pythonfmu here.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from . import dem_catalogue, dem_fines, dem_table
from .fmi_variables import check_parameters, problem, variable
from .integrators import Scheme
from .loading import TABLE4_ORE, BedMass, CarriedOre, OreProperties
from .parameters import (PAPER_NAME_OF_FIELD, DeckGeometry, ParameterError, ScreenParameters,
                         field_info, reference_empty_screen, screen_from_paper_names)
from .stepper import Stepper
from .products import PRODUCT_NAMES, FamilyHoldup, ProductSplit
from .simulation import INPUT_NAMES, OUTPUT_NAMES, ExciterMode, OreMode, ScreenSimulation, SimulationConfig
from .steady_state import periodic_steady_state

__all__ = ["INTERFACE", "OUTPUTS", "INPUTS", "FLOW_OUTPUTS", "LAYOUT", "ParametersInvalid",
           "CLASS_SIZES_MM", "FEED_RATE_MAX_KG_S",
           "config_from_parameters", "build_stepper", "parameter_defaults",
           "PARAMETER_STARTS_FILE", "interface_with_starts", "read_parameter_starts",
           "CLASS_SIZES_FILE", "read_class_sizes", "make_interface", "flow_outputs", "Layout"]

_REF = reference_empty_screen()
_LIB_UNIT = {"kg m2": "kg.m2", "N s/m": "N.s/m", "N m": "N.m"}   # FMI names units with dots

# FMU parameter name -> field of the EMPTY screen's ScreenParameters (the paper's names)
_SCREEN_FIELD = {n: f for f, n in PAPER_NAME_OF_FIELD.items()}
_ORE_MODES = {0: "empty", 1: "ore with the screen", 2: "DEM table", 3: "inputs only"}
_EXCITERS = {0: "constant speed f", 1: "unbalanced mass, speed input"}


def _decades(ref_low, ref_high=None, zero=False):
    """[min, max] six decades beyond the reference values, rounded out to powers of ten (0
    as min where 0 is a value the model takes: no damping, no unbalance given)."""
    lo = 0.0 if zero else float(f"1e{math.floor(math.log10(ref_low)) - 6}")
    return lo, float(f"1e{math.ceil(math.log10(ref_high or ref_low)) + 6}")


# Declared ranges. FMI 2 bounds are inclusive and the FMU accepts exactly what it declares
# (an importer checks values against the declared range). A quantity the model needs positive
# (a mass, a stiffness, a frequency, a step) gets a positive floor and every parameter a
# ceiling, six decades either side of the reference screen's value (Table 3 and 4), rounded
# out to powers of ten: far beyond any vibrating screen either way, and near enough that
# the model's products of parameters (K a^2 up to 1e27, (2 pi f)^2 M up to 4e28, F / M up
# to 1e15) stay far from overflow and underflow, so no value in range makes the arithmetic
# fail. What a combination gives is checked where it shows: the supports' distance
# (a_em + b_em), the start state (on its supports, finite outputs), every step.
_LENGTH = 10.0 ** (math.ceil(math.log10(_REF.a + _REF.b)) + 6)       # 1e7 m
_RANGE = {
    "F": _decades(_REF.F, zero=True),
    # one excitation period must fit the stroke window's 65 536 substeps at h_max <= 0.1 s
    # (f >= 1.6e-4 Hz), so the floor is 1e-3 Hz rather than six decades down (1e-5 Hz)
    "f": (1e-3, _decades(_REF.f)[1]),
    "alpha": (0.0, math.pi), "beta": (-math.pi / 2, math.pi / 2),
    "M_em": _decades(_REF.M), "I_em": _decades(_REF.I),
    **{n: (-_LENGTH, _LENGTH) for n in ("h_em", "a_em", "b_em", "p_em", "a_ore", "h_ore")},
    "c": (0.0, _LENGTH), "d": (0.0, _LENGTH),
    **{n: _decades(_REF.K_ax, _REF.K_ay) for n in ("K_ax", "K_bx", "K_ay", "K_by")},
    **{n: _decades(_REF.C_ay, zero=True) for n in ("C_ax", "C_bx", "C_ay", "C_by")},
    "M_ore": _decades(TABLE4_ORE.M_ore), "I_ore": _decades(TABLE4_ORE.I_ore, zero=True),
    "dem_scale": _decades(12.0), "m_e": _decades(_REF.unbalance_kg_m, zero=True),
    "h_max": (_decades(5e-4)[0], 0.1),
}
# The supports must be apart: a_em + b_em at least this (six decades below the reference's
# 5.95 m), else the screen turns freely about one point and K is singular.
_MIN_SUPPORT_DISTANCE = float(f"1e{math.floor(math.log10(_REF.a + _REF.b)) - 6}")


def _from_library(name, cls, field, start, prefix="", suffix=" (parameter card, Table 3)",
                  display=None):
    """A parameter whose unit and description are the library field's, with its declared
    range (_RANGE)."""
    meta = field_info(cls, field)
    low, high = _RANGE[name]
    return variable(name, "Real", "parameter", start,
                    f"{prefix}{meta['description']}{suffix}",
                    _LIB_UNIT.get(meta["unit"], meta["unit"]), display, low, high)


def _screen(name, prefix="", display=None):
    return _from_library(name, ScreenParameters, _SCREEN_FIELD[name],
                         getattr(_REF, _SCREEN_FIELD[name]), prefix, display=display)


def _p(name, type_, start, description, unit=None, range_of=None, **kw):
    if range_of is not None:
        kw["min"], kw["max"] = _RANGE[range_of]
    return variable(name, type_, "parameter", start, description, unit, **kw)


_DEPENDS = "(0 in other ore modes)"
# The production run's feed, all size classes: Table 1's 78.231 t/h of the 1/12 slice,
# 938.8 t/h for the machine (the FMU's default feed_rate: the paper's Case 2).
_PRODUCTION_FEED_KG_S = 12.0 * 78.231 / 3.6
# Inputs accept what they declare, and a value outside is discarded naming it, so that no
# single step can put the FMU where good inputs cannot step on. The external forces reach
# the exciter force parameter's ceiling (1e13 N), the moment that force's at 10 m, the
# speed the frequency parameter's ceiling; beyond them the screen could only leave its
# supports. The feed stops at ten times the default family's heaviest run (150 % of the
# production feed): the holdup relaxes toward the steady holdup of the feed held, so a
# feed in range keeps it below that of ten times the heaviest run (about 102 t of the
# simulated classes on the default family, static sag a few cm), whatever the step size.
_FORCE_MAX_N = _RANGE["F"][1]
_MOMENT_MAX_NM = 10.0 * _FORCE_MAX_N
_SPEED_MAX_RAD_S = 2.0 * math.pi * _RANGE["f"][1]
FEED_RATE_MAX_KG_S = 10.0 * 1.5 * _PRODUCTION_FEED_KG_S
# The size classes of Table 1's feed; the per-class product flows are declared for each
# (those a DEM run did not simulate stay 0: their feed is in unsimulated_rate).
CLASS_SIZES_MM = (76.0, 45.0, 21.0, 19.0, 12.0, 10.0)

# description, unit, display unit (and ranges) of the dynamics' inputs and outputs, by the
# library's names: INTERFACE lists them in the library's order (simulation.INPUT_NAMES,
# OUTPUT_NAMES), then the feed and the product flows
_INPUT_SPEC = {
    "F_x_ext": ("external horizontal force at the cm (held over a step); reported in F_load_x",
                "N", "kN", -_FORCE_MAX_N, _FORCE_MAX_N),
    "F_y_ext": ("external vertical force at the cm (held over a step); reported in F_load_y",
                "N", "kN", -_FORCE_MAX_N, _FORCE_MAX_N),
    "M_ext": ("external moment about the cm, counter-clockwise (held over a step); reported "
              "in M_load_z", "N.m", "kN.m", -_MOMENT_MAX_NM, _MOMENT_MAX_NM),
    "exciter_speed": ("exciter 1: exciter shaft speed (held over a step); ignored with "
                      "exciter 0", "rad/s", "Hz", 0.0, _SPEED_MAX_RAD_S),
}
_OUTPUT_SPEC = {
    "x": ("horizontal displacement of the cm from static equilibrium (positive from A toward "
          "B)", "m", "mm"),
    "y": ("vertical displacement of the cm from static equilibrium", "m", "mm"),
    "theta": ("rotation of the screen, counter-clockwise", "rad", "deg"),
    "v_x": ("horizontal velocity of the cm", "m/s", "mm/s"),
    "v_y": ("vertical velocity of the cm", "m/s", "mm/s"),
    "v_theta": ("angular velocity of the screen", "rad/s", "deg/s"),
    "a_x": ("horizontal acceleration of the cm", "m/s2", None),
    "a_y": ("vertical acceleration of the cm", "m/s2", None),
    "a_theta": ("angular acceleration of the screen", "rad/s2", None),
    "A.x": ("horizontal displacement of support point A (discharge end)", "m", "mm"),
    "A.y": ("vertical displacement of support point A", "m", "mm"),
    "B.x": ("horizontal displacement of support point B (feed end)", "m", "mm"),
    "B.y": ("vertical displacement of support point B", "m", "mm"),
    "A.F_x": ("dynamic horizontal force of support A on the foundation (preload excluded)",
              "N", "kN"),
    "A.F_y": ("dynamic vertical force of support A on the foundation (preload excluded)",
              "N", "kN"),
    "B.F_x": ("dynamic horizontal force of support B on the foundation (preload excluded)",
              "N", "kN"),
    "B.F_y": ("dynamic vertical force of support B on the foundation (preload excluded)",
              "N", "kN"),
    "F_load_x": ("horizontal force applied now at the cm besides the exciter and the supports: "
                 "the DEM table's ore force (ore_mode 2) plus the input F_x_ext", "N", "kN"),
    "F_load_y": ("vertical force applied now at the cm besides the exciter and the supports: "
                 "the DEM table's ore force (ore_mode 2) plus the input F_y_ext", "N", "kN"),
    "M_load_z": ("moment applied now about the cm besides the exciter's: the DEM table's ore "
                 "moment (ore_mode 2) plus the input M_ext", "N.m", "kN.m"),
    "stroke_A": ("stroke at support A: peak-to-peak along the major axis of its orbit over the "
                 "last whole excitation period; 0 until one period has passed", "m", "mm", 0.0),
    "stroke_B": ("stroke at support B, as stroke_A", "m", "mm", 0.0),
    "stroke_angle_A": ("direction of the stroke at A from horizontal, in [0, pi); 0 until one "
                       "period has passed", "rad", "deg", 0.0, math.pi),
}
def flow_outputs(class_sizes_mm=CLASS_SIZES_MM) -> tuple:
    """The product flows, holdups and regime outputs, then the per-class flows of these
    size classes (in this order)."""
    return (tuple(f"{p}_rate" for p in PRODUCT_NAMES) + ("ore_holdup", "unsimulated_holdup")
            + ("throw_number_feed", "throw_number_discharge", "ore_regime")
            + tuple(f"{p}_{d:g}mm_rate" for p in PRODUCT_NAMES[:3] for d in class_sizes_mm))


def _flow_spec(class_sizes_mm) -> dict:
    return {
        **{f"{product}_rate": (f"ore_mode 2: {what} {_DEPENDS}", "kg/s", "t/h")
           for product, what in zip(PRODUCT_NAMES, (
               "oversize: ore leaving over the upper deck's end",
               "middlings: ore through the upper deck, leaving over the lower deck's end",
               "undersize: ore through both decks",
               "feed size classes the DEM runs did not simulate (below their smallest size), "
               "leaving unsplit: the runs do not say where they go"))},
        "ore_holdup": ("ore_mode 2: ore of the simulated size classes on the decks: the ore "
                       "whose DEM force is applied " + _DEPENDS, "kg"),
        "unsimulated_holdup": ("ore_mode 2: feed of the size classes the DEM runs did not "
                               "simulate, on the decks (residence time of the simulated ore at "
                               "its holdup), carried as mass at the reference run's bed with "
                               "its weight in F_load " + _DEPENDS, "kg"),
        **{f"throw_number_{end}": (f"ore_mode 2: throw number at the upper deck's {end} end: "
                                   "amplitude of the deck-normal acceleration over g cos(beta) "
                                   "of the steady motion at the exciter's present speed (0 "
                                   "without a regime law, and in other ore modes)", "1")
           for end in ("feed", "discharge")},
        "ore_regime": ("ore_mode 2: how the ore acts (docs/fmu.md, Regimes): 0 exciter at rest, "
                       "1 riding the decks as mass, 2 between, 3 the DEM tables' force (0 in "
                       "other ore modes)", "1"),
        **{f"{product}_{d:g}mm_rate": (f"ore_mode 2: {product} flow of the {d:g} mm size class "
                                       f"(0 if the DEM runs did not simulate it) {_DEPENDS}",
                                       "kg/s", "t/h")
           for product in PRODUCT_NAMES[:3] for d in class_sizes_mm},
    }


FLOW_OUTPUTS = flow_outputs()

INTERFACE = (
    [_screen("F"), _screen("f"), _screen("alpha", display="deg"), _screen("beta", display="deg")]
    + [_screen(n, "empty screen: ") for n in ("M_em", "I_em", "h_em", "a_em", "b_em", "p_em")]
    + [_from_library(n, DeckGeometry, n, {"c": 1.065, "d": 1.220}[n],
                     suffix=" (parameter card, Table 3; the deck's end for the throw numbers "
                            "of ore_mode 2, otherwise geometry only)") for n in ("c", "d")]
    + [_screen(n, display=("kN/mm" if n.startswith("K") else None))
       for n in ("K_ax", "K_bx", "K_ay", "K_by", "C_ax", "C_bx", "C_ay", "C_by")]
    + [_p("M_ore", "Real", TABLE4_ORE.M_ore, "Case 1: mass of the ore on the decks, full machine "
          "(Table 4)", "kg", range_of="M_ore"),
       _p("I_ore", "Real", TABLE4_ORE.I_ore, "Case 1: moment of inertia of the ore about its own "
          "cm, full machine (Table 4)", "kg.m2", range_of="I_ore"),
       _p("a_ore", "Real", TABLE4_ORE.a_ore, "Case 1: distance along AB from support A to the "
          "foot of the ore's cm (Table 4)", "m", range_of="a_ore"),
       _p("h_ore", "Real", TABLE4_ORE.h_ore, "Case 1: height of the ore's cm above the line AB "
          "(Table 4)", "m", range_of="h_ore"),
       _p("nonlinear", "Boolean", False, "true: exact rotation of the support points and of the "
          "exciter force (nonlinear model); false: the consistent linearisation"),
       _p("ore_mode", "Integer", 2, "ore: 0 empty screen, 1 ore moving with the screen (Case 1, "
          "added to the body), 2 force replayed from the DEM table dem_table (Case 2, "
          "empty-screen body), 3 ore force from the inputs F_x_ext, F_y_ext, M_ext only",
          min=0, max=3, choices=_ORE_MODES),
       _p("dem_table", "String", dem_catalogue.DEFAULT_TABLE_NAME,
          "ore_mode 2: name of a DEM force table or of a family of tables at several feeds "
          "(dem_tables/families.toml) shipped in the FMU's resources (dem_tables/<name>), "
          "or a path: to a table folder, to a folder whose families.toml holds one family, "
          "or <folder>/<family name>"),
       _p("dem_scale", "Real", 12.0, "ore_mode 2: factor from the DEM slice's forces to the "
          "machine's (the slice is 1/12 of the width)", "1", range_of="dem_scale"),
       _p("carry_unsimulated", "Boolean", True, "ore_mode 2: true: the feed's size classes the "
          "DEM runs did not simulate (unsimulated_holdup) ride with the screen as mass, their "
          "weight in F_load; false: they load nothing, as in the runs themselves"),
       _p("ore_regimes", "Boolean", True, "ore_mode 2: true: the ore acts as the decks' throw "
          "says (the family's regime law: riding as mass at a standstill and low speeds, the "
          "DEM tables at the runs' speed; docs/fmu.md, Regimes); false: the tables' force "
          "whatever the speed"),
       _p("exciter", "Integer", 0, "exciter: 0 constant speed, F sin(2 pi f t); 1 unbalanced "
          "mass m_e driven by the input exciter_speed, force m_e exciter_speed^2 sin(phase)",
          min=0, max=1, choices=_EXCITERS),
       _p("m_e", "Real", 0.0, "exciter 1: unbalance m_u e; 0 means derive it as F / (2 pi f)^2 "
          "(135.0 kg m for the reference screen)", "kg.m", range_of="m_e"),
       _p("h_max", "Real", 5e-4, "largest internal Newmark step; each doStep takes "
          "ceil(step / h_max) equal substeps", "s", display="ms", range_of="h_max"),
       _p("newmark_gamma", "Real", 0.5, "Newmark gamma (1/2: no numerical damping; above 1/2 "
          "the scheme damps and is first order)", "1", min=0.5, max=1.0),
       _p("newmark_beta", "Real", 0.25, "Newmark beta (1/4 average acceleration, 1/6 linear "
          "acceleration, 0 central difference)", "1", min=0.0, max=0.5),
       _p("start_steady", "Boolean", True, "true: start from the periodic steady state of the "
          "linear model at constant speed (exciter 0; with a DEM table plus its static "
          "offset); with exciter 1 the screen starts at rest, at the static offset of the DEM "
          "table's mean force in ore_mode 2. false: start at rest at static equilibrium")]
    + [variable(n, "Real", "input", 0.0, *_INPUT_SPEC[n]) for n in INPUT_NAMES]
    + [variable("feed_rate", "Real", "input", _PRODUCTION_FEED_KG_S,
                "ore_mode 2: feed reaching the screen, all size classes, full machine (held over "
                "a step; default: the production DEM run's, 938.8 t/h; at most ten times the "
                "default family's heaviest run, 14 082 t/h); its simulated classes fill the ore "
                "holdup, whose mass sets the DEM tables' ore force; the others go to "
                "unsimulated_holdup", "kg/s", "t/h", min=0.0, max=FEED_RATE_MAX_KG_S)]
    + [variable(n, "Real", "output", None, *_OUTPUT_SPEC[n]) for n in OUTPUT_NAMES]
)


def make_interface(class_sizes_mm=CLASS_SIZES_MM) -> list:
    """The FMU's variables with per-class flows for these size classes (a screen's own
    FMU: its tables' classes; the shipped FMU: Table 1's)."""
    spec = _flow_spec(class_sizes_mm)
    return list(_BASE_INTERFACE) + [variable(n, "Real", "output", None, *spec[n], min=0.0)
                                    for n in flow_outputs(class_sizes_mm)]


_BASE_INTERFACE = INTERFACE
INTERFACE = make_interface()

OUTPUTS = OUTPUT_NAMES + FLOW_OUTPUTS
INPUTS = INPUT_NAMES + ("feed_rate",)


class Layout:
    """Where the FMU's variables sit by valueReference (their index in INTERFACE): the
    dynamics' inputs (INPUT_NAMES) then feed_rate; the dynamics' outputs (OUTPUT_NAMES)
    then the flows (FLOW_OUTPUTS). The slave's slices and the FMU state's sizes come from
    here."""

    def __init__(self, interface):
        index = {v["name"]: vr for vr, v in enumerate(interface)}

        def span(names):
            first = index[names[0]]
            if [index[n] for n in names] != list(range(first, first + len(names))):
                raise ValueError(f"the variables {names[0]} ... {names[-1]} are not in a row")
            return slice(first, first + len(names))
        self.inputs = span(INPUT_NAMES)
        self.feed = index["feed_rate"]
        self.outputs = span(OUTPUT_NAMES)
        # the flows: every output after the dynamics' (their per-class part depends on
        # the FMU's size classes, make_interface)
        flows = tuple(v["name"] for v in interface[self.outputs.stop:]
                      if v["causality"] == "output")
        self.flows = span(flows)
        self.every_output = span(OUTPUT_NAMES + flows)   # what an importer reads after a step
        self.n_inputs, self.n_outputs, self.n_flows = (len(INPUT_NAMES), len(OUTPUT_NAMES),
                                                       len(flows))
        # the per-class flows' size classes, in their order
        self.class_sizes_mm = tuple(float(n[len("oversize_"):-len("mm_rate")])
                                    for n in flows if n.startswith("oversize_")
                                    and n.endswith("mm_rate"))


LAYOUT = Layout(INTERFACE)
_SPEC = {v["name"]: v for v in INTERFACE}


class ParametersInvalid(ParameterError):
    """One or more parameters are invalid; ``problems`` lists every message."""

    def __init__(self, problems: list):
        self.problems = problems
        ValueError.__init__(self, "; ".join(problems))
        self.name, self.value, self.allowed = None, None, None


def parameter_defaults(interface=None) -> dict:
    """The FMU's parameters at their start values (of INTERFACE, or of ``interface``: a
    screen's own, ``interface_with_starts``)."""
    return {v["name"]: v["start"] for v in (INTERFACE if interface is None else interface)
            if v["causality"] == "parameter"}


# A screen's own FMU (build_fmu.py --screen) declares other start values than INTERFACE's:
# this file of its resources holds them ({name: value}), and the slave starts from them.
PARAMETER_STARTS_FILE = "parameter_starts.json"


# Where INTERFACE's descriptions say a start value comes from: a start of another screen's
# cites its own source there instead.
_START_CITATIONS = ("parameter card, Table 3", "Table 4", "the slice is 1/12 of the width",
                    "default: the production DEM run's, 938.8 t/h")


def interface_with_starts(starts: dict, source: str | None = None, interface=None) -> list:
    """INTERFACE with other start values for some parameters and inputs (names as declared;
    a Real may be given as an int); ``source`` (e.g. the screen file's name) replaces the
    citation of the reference's values in their descriptions. Raises ParametersInvalid
    listing every unknown name, every output and every value outside its variable's range."""
    interface = INTERFACE if interface is None else interface
    problems = [f"{name!r} is not a parameter or input of the FMU" for name in starts
                if name not in _SPEC or _SPEC[name]["causality"] == "output"]
    out = []
    for spec in interface:
        name = spec["name"]
        if name in starts and spec["causality"] != "output":
            value = starts[name]
            if spec["type"] == "Real" and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            spec = dict(spec, start=value)
            if source is not None:
                for citation in _START_CITATIONS:
                    spec["description"] = spec["description"].replace(citation,
                                                                      f"start: {source}")
            text = problem(spec, value)
            if text is not None:
                problems.append(f"start value: {text}")
        out.append(spec)
    if problems:
        raise ParametersInvalid(problems)
    return out


# A screen's own FMU whose tables simulated other size classes than Table 1's lists them
# in this file of its resources ([d_mm, ...]): its per-class flows are theirs.
CLASS_SIZES_FILE = "class_sizes_mm.json"


def read_class_sizes(resources) -> tuple:
    """The per-class flows' size classes an FMU's resources declare (CLASS_SIZES_FILE), else
    Table 1's."""
    if resources is None or not (Path(resources) / CLASS_SIZES_FILE).is_file():
        return CLASS_SIZES_MM
    sizes = json.loads((Path(resources) / CLASS_SIZES_FILE).read_text(encoding="utf-8"))
    if not (isinstance(sizes, list) and sizes and all(
            isinstance(d, (int, float)) and not isinstance(d, bool) and d > 0 for d in sizes)):
        raise ParametersInvalid([f"{Path(resources) / CLASS_SIZES_FILE}: {sizes!r}; expected a "
                                 "list of size classes in mm"])
    return tuple(float(d) for d in sizes)


def read_parameter_starts(resources) -> dict:
    """The start values an FMU's resources declare (PARAMETER_STARTS_FILE), {} if none."""
    if resources is None:
        return {}
    path = Path(resources) / PARAMETER_STARTS_FILE
    if not path.is_file():
        return {}
    starts = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(starts, dict):
        raise ParametersInvalid([f"{path}: a JSON {type(starts).__name__}; expected an object "
                                 "of start values by variable name"])
    return starts


def config_from_parameters(values: dict, tables_dir=None) -> SimulationConfig:
    """A SimulationConfig from the FMU's parameter values (names as INTERFACE declares them;
    ``start_time`` too, default 0). ``tables_dir``: where a dem_table name is looked up (the
    FMU's resources; default the repository's dem_tables/).

    Raises ParametersInvalid listing every value outside INTERFACE's ranges, or
    ParameterError naming the FMU variables for what a combination of them gives (the
    supports' distance a_em + b_em, the derived unbalance, an unknown or malformed table).
    """
    problems = check_parameters(INTERFACE, lambda name: values[name])
    t0 = values.get("start_time", 0.0)
    if not (isinstance(t0, (int, float)) and math.isfinite(t0)):
        problems.append(f"fmi2SetupExperiment startTime = {t0!r} s is invalid: expected a "
                        "finite time")
    if problems:
        raise ParametersInvalid(problems)
    h_max = values["h_max"]
    if not t0 + h_max > t0:
        # Every step must advance the clock (Stepper); at startTime a step of h_max must.
        raise ParametersInvalid([
            f"fmi2SetupExperiment startTime = {t0!r} s is invalid: expected a time at which a "
            f"step of h_max = {h_max!r} s advances the clock (|startTime| below about "
            f"{h_max * 2.0 ** 52:.2g} s; the doubles at {t0!r} s are {math.ulp(t0):.3g} s "
            "apart)"])
    a, b = values["a_em"], values["b_em"]
    if not a + b >= _MIN_SUPPORT_DISTANCE:
        raise ParameterError("a_em + b_em", a + b,
                             f"at least {_MIN_SUPPORT_DISTANCE:g} m, the distance along AB "
                             f"between the supports A and B (a_em = {a!r} m, b_em = {b!r} m)")
    try:
        screen = screen_from_paper_names(values)
    except ParameterError as e:
        raise ParameterError(PAPER_NAME_OF_FIELD.get(e.name, e.name), e.value, e.allowed) from None
    ore = OreProperties(M_ore=values["M_ore"], I_ore=values["I_ore"], a_ore=values["a_ore"],
                        h_ore=values["h_ore"])
    ore_mode = OreMode(values["ore_mode"])
    exciter = ExciterMode(values["exciter"])
    m_e = float(values["m_e"])
    if exciter == ExciterMode.UNBALANCED_INPUT and m_e == 0.0:
        derived = screen.unbalance_kg_m
        if not (math.isfinite(derived) and derived > 0.0):
            raise ParameterError("m_e", m_e, f"an unbalance > 0 kg m for exciter 1, or 0 with "
                                 f"F > 0 to derive it as F / (2 pi f)^2 (F = {screen.F!r} N, f = "
                                 f"{screen.f!r} Hz give {derived!r} kg m)")
    table = carried = None
    if ore_mode == OreMode.DEM_TABLE:
        table = load_dem_table(values["dem_table"], float(values["dem_scale"]), tables_dir)
        law = table.regime_law if values["ore_regimes"] else None
        carried = carried_ore(table, screen, bool(values["carry_unsimulated"]), law)
    return SimulationConfig(
        screen=screen, ore_mode=ore_mode, ore=ore, dem_table=table, carried_ore=carried,
        regime_law=None if carried is None else law,
        deck_ends_m=(float(values["c"]), float(values["d"])),
        nonlinear=bool(values["nonlinear"]), exciter=exciter,
        unbalance_kg_m=None if m_e == 0.0 else m_e, h_max=float(values["h_max"]),
        scheme=Scheme.newmark(float(values["newmark_gamma"]), float(values["newmark_beta"])),
        # The simulation runs on the time since startTime, the exciter angle 0 there; the
        # Stepper maps the importer's clock onto it. Far from 0 the importer's clock is
        # coarse (doubles 1.2e-7 s apart at 1e9 s, a phase step of 1e-5 rad at 15.75 Hz):
        # on it a start at a plant's epoch time would not be the same motion.
        start_steady=bool(values["start_steady"]), t0=0.0)


def load_dem_table(name_or_path: str, scale: float, tables_dir=None):
    """dem_catalogue.load_family (a family of tables, or one table), its failures as
    ParameterError naming the FMU's dem_table."""
    try:
        return dem_catalogue.load_family(name_or_path, scale, tables_dir)
    except dem_catalogue.TableNotFound as e:
        raise ParameterError("dem_table", name_or_path, e.expected) from None
    except (dem_table.TableError, OSError) as e:
        raise ParameterError("dem_table", name_or_path, f"a valid DEM force table ({e})") from None


def carried_ore(family, screen: ScreenParameters, unsimulated: bool = True, law="family"):
    """The ore a family's Case 2 screen carries as mass (loading.CarriedOre), placed as the
    family's reference run placed its bed (its Case 1 ore: where its cm sits, its radius
    of gyration), the only place the runs show for ore on these decks: the feed's classes
    its runs did not simulate, (1 - s) / s kg for every kg of simulated ore (s the
    simulated share of the feed; none with ``unsimulated`` false), and, with a regime law
    (``law``: the family's own by default, None for none), the ore that rides the decks. None where there is nothing to carry, or the family
    cannot follow a holdup (a table without its run's holdup or feed)."""
    if family.fixed_reason is not None:
        return None
    share = family.simulated_share
    per_kg = (1.0 - share) / share if unsimulated and share < 1.0 else 0.0
    if law == "family":
        law = family.regime_law
    if per_kg == 0.0 and law is None:
        return None
    try:
        ore = family.reference.table.case1_ore()
    except dem_table.TableError:
        return None
    return CarriedOre(BedMass.of_ore(screen, ore), per_kg)


def _ore_holdup(family, values: dict, feed_kg_s: float):
    """(FamilyHoldup or None, warnings) of a family's runs, started for the feed held at
    initialisation: its steady holdup with start_steady, empty decks at rest. The holdup
    needs the runs' holdups and feeds; the products need their partition data too."""
    text = problem(_SPEC["feed_rate"], feed_kg_s)
    if text is not None:
        raise ParametersInvalid([f"{text} (the feed held at initialisation sets the decks' "
                                 "start holdup)"])
    if family.fixed_reason is not None:
        return None, [f"no ore holdup and no product flows: {family.fixed_reason}; the ore "
                      "force is the table's own whatever the feed, the *_rate and "
                      "unsimulated_holdup outputs stay 0"]
    scale = float(values["dem_scale"])
    warnings = []
    try:
        splits = [ProductSplit.from_table(r.table, scale) for r in family.all_members]
    except (ValueError, KeyError, TypeError, AttributeError, ZeroDivisionError) as e:
        why = str(e) if isinstance(e, ValueError) else \
            f"{family.source}: malformed partition metadata ({type(e).__name__}: {e})"
        splits = None
        warnings.append(f"no product split: {why}; the ore holdup follows the feed, the "
                        "oversize, middlings and undersize flows stay 0")
    holdup = FamilyHoldup(family, splits)
    if values["start_steady"]:
        holdup.start_steady(feed_kg_s)
    return holdup, warnings


def _table_mismatches(family, values: dict) -> list:
    """Warnings where the screen the parameters describe is not the one the DEM tables were
    run for (the drive frequency, the deck's slope and length) or a table is not a steady
    state: the force is then replayed outside what its runs cover."""
    out, name = [], values["dem_table"]
    seen = set()
    for member in family.all_members:
        table = member.table
        meta = table.metadata
        source = Path(table.source).name
        if not meta["loop"].get("steady", False) and source not in seen:
            seen.add(source)
            out.append(f"the DEM table {source!r} (dem_table = {name!r}) is marked unsteady: its "
                       "run had not levelled (made with postprocess --allow-unsteady), so its "
                       "holdup, force and products are not a steady state of that feed")
    table = family.reference.table
    f_table = table.frequency_hz
    if abs(values["f"] - f_table) > 1e-3 * f_table:
        out.append(f"parameter f = {values['f']!r} Hz differs from the drive frequency of the "
                   f"DEM runs of dem_table = {name!r}, {f_table:g} Hz: the ore force is those "
                   "runs' replayed by exciter phase, not a run at this frequency")
    geometry = table.metadata.get("run", {}).get("config_values", {}).get("geometry")
    if isinstance(geometry, dict):
        slope = geometry.get("slope_deg")
        beta_deg = math.degrees(values["beta"])
        if isinstance(slope, (int, float)) and abs(beta_deg - slope) > 0.05:
            out.append(f"parameter beta = {values['beta']!r} rad ({beta_deg:.3g} deg) differs "
                       f"from the slope of the decks the DEM runs of dem_table = {name!r} had, "
                       f"{slope:g} deg")
        try:
            run_length = float(geometry["n_modules"]) * float(geometry["module_length_m"])
        except (KeyError, TypeError, ValueError):
            run_length = None
        length = values["c"] + values["a_em"] + values["b_em"] + values["d"]
        if run_length is not None and abs(length - run_length) > 1e-3 * run_length:
            out.append(f"the decks' length c + a_em + b_em + d = {length:.4g} m differs from that "
                       f"of the decks the DEM runs of dem_table = {name!r} had, "
                       f"{run_length:.4g} m")
    return out


def build_stepper(values: dict, feed_kg_s: float = _PRODUCTION_FEED_KG_S, tables_dir=None,
                  class_sizes_mm=CLASS_SIZES_MM):
    """(Stepper, warnings) for the FMU's parameter values and the feed held at
    initialisation: the simulation, and in ore_mode 2 the ore holdup the feed drives, whose
    mass sets the tables' force (warnings: why there is none, if the tables lack partition
    data).

    The start state gets the checks every step's end gets: a screen on its supports, with
    finite outputs; ParameterError names the parameters that put it elsewhere."""
    cfg = config_from_parameters(values, tables_dir)
    holdup, warnings = None, []
    if cfg.ore_mode == OreMode.DEM_TABLE:
        holdup, warnings = _ore_holdup(cfg.dem_table, values, feed_kg_s)
        warnings = _table_mismatches(cfg.dem_table, values) + warnings
        if holdup is not None and holdup.splits is not None:
            sizes = sorted({float(d) for sp in holdup.splits for d, *_ in sp.classes})
            missing = [d for d in sizes if d not in class_sizes_mm]
            if missing:
                warnings.append(
                    f"the DEM runs' size classes {', '.join(f'{d:g}' for d in missing)} mm "
                    f"have no per-class outputs in this FMU (it has "
                    f"{', '.join(f'{d:g}' for d in class_sizes_mm)} mm): their flows are in "
                    "oversize_rate, middlings_rate and undersize_rate only")
        if holdup is not None:
            cfg.ore_holdup_kg = holdup.mass_kg
    try:
        # Overflow to inf or NaN shows in the start state, which is checked next.
        with np.errstate(all="ignore"):
            sim = ScreenSimulation(cfg)
    except (ArithmeticError, np.linalg.LinAlgError) as e:
        # Not expected within the declared ranges; if a combination gets there, say so
        # with the parameters that were changed.
        raise ParameterError("(combination)", _changed(values),
                             f"parameters for which the model's arithmetic is defined "
                             f"({type(e).__name__}: {e})") from None
    _check_start(sim, cfg, values)
    if cfg.ore_mode == OreMode.DEM_TABLE:
        warnings += _static_tilt(sim, cfg)
        if sim.speed_runs_note is not None:
            warnings.append(sim.speed_runs_note)
    stepper = Stepper(sim, holdup, class_sizes_mm, [_SPEC[n] for n in INPUTS],
                      start_time=float(values.get("start_time", 0.0)))
    if cfg.ore_mode == OreMode.DEM_TABLE:
        if dem_catalogue.is_path(values["dem_table"]):
            stepper.notes.append(_outside_table_note(values["dem_table"], cfg.dem_table))
        stepper.notes.extend(n for n in (dem_fines.fines_rule_note(m.table)
                                         for m in cfg.dem_table.all_members) if n)
    return stepper, warnings


# The decks' static tilt under the ore may change their slope by this share of it before
# the FMU says the DEM tables (run on the design slope) no longer describe the bed.
STATIC_TILT_REL = 0.05


def _static_tilt(sim: ScreenSimulation, cfg: SimulationConfig) -> list:
    """A warning when the ore's mean load (with a weakened support, say) tilts the decks
    by STATIC_TILT_REL of their slope or more: the runs had the design slope."""
    mean = sim._dem.mean_force(sim.ore_holdup_kg) + sim._carried_weight(sim.ore_holdup_kg)
    q = np.linalg.solve(sim.model.K, mean)
    beta = sim.body.beta
    if abs(q[2]) < STATIC_TILT_REL * beta:
        return []
    return [f"the ore's mean load tilts the decks by {math.degrees(q[2]):+.2f} deg (sag "
            f"{q[1] * 1e3:.0f} mm at the cm) against their slope of {math.degrees(beta):.2f} "
            f"deg: the DEM tables were run on the design slope, so the bed's transport and "
            "force at this slope are outside what they measured"]


def _outside_table_note(path: str, family) -> str:
    """What identifies tables from outside the FMU's own: where each is and its digest."""
    parts = [f"{str(Path(m.table.source).resolve())!r}, SHA-256 of forces.csv + "
             f"metadata.json {dem_table.folder_digest(m.table.source)}" for m in family.all_members]
    what = "a table folder" if len(parts) == 1 else f"a family of {len(parts)} table folders"
    return f"dem_table = {path!r}: {what} outside the FMU's resources, " + "; ".join(parts)


def _changed(values: dict) -> str:
    """The parameters that differ from their start values, as 'name = value' text."""
    spec = {v["name"]: v for v in INTERFACE if v["causality"] == "parameter"}
    diff = [f"{n} = {v!r}" for n, v in values.items() if n in spec and v != spec[n]["start"]]
    if values.get("start_time", 0.0) != 0.0:
        diff.append(f"startTime = {values['start_time']!r}")
    return ", ".join(diff) or "all at their start values"


def _vec(v, units=("m", "m", "rad")) -> str:
    return ", ".join(f"{x:.3g} {u}" for x, u in zip(v, units))


def _check_start(sim: ScreenSimulation, cfg: SimulationConfig, values: dict):
    z = sim.state.as_vector().tolist()
    integ = sim.integrator
    off = not all(math.isfinite(x) for x in z) or max(abs(z[0]), abs(z[1])) > \
        integ.max_displacement_m or abs(z[2]) > integ.max_rotation_rad
    row = [] if off else sim.output_row()
    bad = [n for n, x in zip(OUTPUT_NAMES, row) if not math.isfinite(x)]
    if off or bad:
        raise _start_error(sim, cfg, values, z, bad)


def _start_error(sim, cfg, values, z, bad_outputs) -> ParameterError:
    """Why the start state fails the checks of every step's end, naming the parameter that
    sets it: the steady response to the exciter (proportional to F), or the static offset
    of the DEM table's mean force (proportional to dem_scale); else the parameters changed."""
    integ, model, body = sim.integrator, sim.model, sim.body
    limits = np.array([integ.max_displacement_m, integ.max_displacement_m,
                       integ.max_rotation_rad])
    if bad_outputs:
        where = f"the start state gives non-finite outputs {', '.join(bad_outputs)}"
    else:
        where = (f"the start state x, y, theta = {_vec(z[:3])} is off the supports (beyond "
                 f"{limits[0]:g} m or {limits[2]:g} rad)")
    changed = f" (parameters changed from their start values: {_changed(values)})"
    dem = cfg.dem_table if cfg.ore_mode == OreMode.DEM_TABLE else None
    static = np.zeros(3)
    with np.errstate(all="ignore"):
        if cfg.start_steady and dem is not None:
            mean_force = dem.mean_force(sim.ore_holdup_kg)
            static = np.linalg.solve(model.K, mean_force)
            if not np.all(np.abs(static) <= limits):
                scale = float(values["dem_scale"])
                ratio = np.min(limits / np.maximum(np.abs(static), 1e-300))
                return ParameterError(
                    "dem_scale", scale,
                    f"at most {scale * ratio:.3g} with the table {values['dem_table']!r} on these "
                    f"supports, or start_steady = false: the table's mean force at this scale, "
                    f"{_vec(mean_force, ('N', 'N', 'N m'))}, moves the screen by "
                    f"{_vec(static)}, and {where}{changed}")
        if cfg.start_steady and cfg.exciter == ExciterMode.CONSTANT_SPEED and body.F > 0.0:
            amplitude = np.abs(periodic_steady_state(model, body.F, body.omega, 0.0).Q)
            room = limits - np.abs(static)
            ratio = np.min(np.where(amplitude > 0, room / np.maximum(amplitude, 1e-300),
                                    np.inf))
            if math.isfinite(ratio) and ratio < 1.0:
                return ParameterError(
                    "F", values["F"],
                    f"at most {body.F * ratio:.3g} N for these supports, masses and f = "
                    f"{body.f:g} Hz, or start_steady = false: the steady response to F has the "
                    f"amplitudes {_vec(amplitude)}, and {where}{changed}")
    return ParameterError("(combination)", _changed(values),
                          f"parameters whose start state is on the supports with finite "
                          f"outputs: {where}")
