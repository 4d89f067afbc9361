"""Parameters of one vibrating screen: rigid body, supports, exciter, deck geometry.

Every value is SI (angles in radians, frequency in Hz as the paper states it). The
reference values come from the project's parameter card
(``docs/parameter_card.md``: Table 3 decoded, Table 4 for the loaded screen).

Each field carries its unit, a description and its allowed range as dataclass metadata,
so that validation, documentation and the FMU's variable declarations read one source.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

__all__ = [
    "ParameterError",
    "ScreenParameters",
    "DeckGeometry",
    "reference_empty_screen",
    "reference_deck_geometry",
    "field_info",
    "PAPER_NAME_OF_FIELD",
    "screen_from_paper_names",
    "deck_geometry_from",
    "paper_names_of_screen",
]


class ParameterError(ValueError):
    """A parameter value is outside its allowed range; the message names it."""

    def __init__(self, name: str, value, allowed: str):
        self.name = name
        self.value = value
        self.allowed = allowed
        super().__init__(f"parameter {name} = {value!r} is invalid: expected {allowed}")


def _p(unit: str, description: str, low=-math.inf, high=math.inf, *,
       low_open=False, high_open=False, default=dataclasses.MISSING):
    return field(default=default, metadata=dict(
        unit=unit, description=description, low=low, high=high,
        low_open=low_open, high_open=high_open))


def field_info(cls, name: str) -> dict:
    """Unit, description and allowed range of one field of a parameter dataclass."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return dict(f.metadata)
    raise KeyError(f"{cls.__name__} has no field {name!r}")


def _range_text(meta) -> str:
    lo, hi = meta["low"], meta["high"]
    left = "(" if meta["low_open"] or lo == -math.inf else "["
    right = ")" if meta["high_open"] or hi == math.inf else "]"
    return f"a finite number in {left}{lo:g}, {hi:g}{right} {meta['unit']}".rstrip()


def _validate_fields(obj) -> None:
    for f in dataclasses.fields(obj):
        meta = f.metadata
        if "unit" not in meta:
            continue
        value = getattr(obj, f.name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f.name, value, "a real number")
        value = float(value)
        ok = math.isfinite(value)
        if ok:
            lo, hi = meta["low"], meta["high"]
            ok = (value > lo if meta["low_open"] else value >= lo) and (
                value < hi if meta["high_open"] else value <= hi)
        if not ok:
            raise ParameterError(f.name, value, _range_text(meta))
        object.__setattr__(obj, f.name, value)


@dataclass(frozen=True)
class ScreenParameters:
    """The rigid body on four spring-dampers, as the dynamic model sees it.

    For the empty screen these are the ``*_em`` values of Table 3; for Case 1 they are
    the loaded values of equations (2a)-(2g) (see ``vibscreen.loading``). Geometry is
    stated relative to the support line AB, which rises at ``beta`` from A (discharge) to
    B (feed); ``a`` and ``b`` are measured along AB from the foot of the cm, ``h``
    perpendicular to it, ``p`` along the cm's normal to the exciter's line of action.
    """

    M: float = _p("kg", "mass of the vibrating body", 0.0, low_open=True)
    I: float = _p("kg m2", "moment of inertia about the centre of mass", 0.0, low_open=True)
    a: float = _p("m", "distance along AB from the foot of the cm to support A")
    b: float = _p("m", "distance along AB from the foot of the cm to support B")
    h: float = _p("m", "height of the cm above the line AB")
    p: float = _p("m", "moment arm of the exciter force (line of action crosses cm + p n)")
    # Closed ranges: every line of action is some alpha in [0, pi] (alpha + pi is the same
    # line with the force reversed), and every slope some beta in [-pi/2, pi/2]; the model
    # is defined at the ends too (loading.loaded_screen divides by nothing).
    alpha: float = _p("rad", "exciter force direction measured from the line AB",
                      0.0, math.pi)
    beta: float = _p("rad", "slope of the line AB (rises from A to B)",
                     -math.pi / 2, math.pi / 2)
    F: float = _p("N", "exciter force amplitude at the nominal speed", 0.0)
    f: float = _p("Hz", "nominal excitation frequency", 0.0, low_open=True)
    K_ax: float = _p("N/m", "horizontal stiffness of support A", 0.0, low_open=True)
    K_bx: float = _p("N/m", "horizontal stiffness of support B", 0.0, low_open=True)
    K_ay: float = _p("N/m", "vertical stiffness of support A", 0.0, low_open=True)
    K_by: float = _p("N/m", "vertical stiffness of support B", 0.0, low_open=True)
    C_ax: float = _p("N s/m", "horizontal damping of support A", 0.0)
    C_bx: float = _p("N s/m", "horizontal damping of support B", 0.0)
    C_ay: float = _p("N s/m", "vertical damping of support A", 0.0)
    C_by: float = _p("N s/m", "vertical damping of support B", 0.0)

    def __post_init__(self):
        _validate_fields(self)
        if self.a + self.b <= 0.0:
            raise ParameterError("a + b", self.a + self.b,
                                 "a positive distance between the supports A and B (m)")

    @property
    def omega(self) -> float:
        """Nominal excitation speed Omega = 2 pi f, rad/s."""
        return 2.0 * math.pi * self.f

    @property
    def unbalance_kg_m(self) -> float:
        """m_u e of an unbalanced-mass exciter giving F at f: F / (2 pi f)^2, kg m."""
        return self.F / self.omega ** 2

    def replace(self, **changes) -> "ScreenParameters":
        """A copy with some values changed (validated again), e.g. a weakened spring."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class DeckGeometry:
    """Where the decks, the feed end and the chute are (Table 3, parameter card).

    ``c`` and ``d`` fix the deck ends relative to the supports; the heights are those of
    the DEM frame at x_dem = 0 (the feed end), decks descending at the slope beta.
    """

    c: float = _p("m", "distance from support B to the feed end", 0.0)
    d: float = _p("m", "distance from support A to the discharge end", 0.0)
    h_m_sup: float = _p("m", "distance from the cm down to the upper deck")
    h_m_inf: float = _p("m", "distance from the cm down to the lower deck")
    y_m_inf: float = _p("m", "lower deck height at the feed end (DEM frame)", 0.0)
    y_m_sup: float = _p("m", "upper deck height at the feed end (DEM frame)", 0.0)
    y_ch: float = _p("m", "chute height (DEM frame)", 0.0)

    def __post_init__(self):
        _validate_fields(self)
        if not self.y_m_inf < self.y_m_sup < self.y_ch:
            raise ParameterError("y_m_inf < y_m_sup < y_ch",
                                 (self.y_m_inf, self.y_m_sup, self.y_ch),
                                 "lower deck below upper deck below the chute")


# Parameter card, Table 3 (decoded): the empty reference screen.
_REFERENCE_EMPTY = dict(
    M=24468.0, I=622443.0, a=2.054, b=3.896, h=0.298, p=1.302,
    alpha=math.radians(135.0), beta=math.radians(5.0),
    F=1322071.0, f=15.75,
    K_ax=2065400.0, K_bx=2065400.0, K_ay=4992000.0, K_by=4992000.0,
    C_ax=10000.0, C_bx=10000.0, C_ay=50000.0, C_by=50000.0,
)


def reference_empty_screen(**changes) -> ScreenParameters:
    """The empty reference screen of the parameter card (Table 3), optionally modified."""
    return ScreenParameters(**{**_REFERENCE_EMPTY, **changes})


def reference_deck_geometry() -> DeckGeometry:
    """Deck and chute geometry of the reference screen (Table 3, parameter card)."""
    return DeckGeometry(c=1.065, d=1.220, h_m_sup=0.020, h_m_inf=0.932,
                        y_m_inf=0.960, y_m_sup=1.875, y_ch=2.575)


# The paper's names of the empty screen's parameters (Table 3: M_em is the empty mass), which
# the FMU's parameters, screen files and the tables' metadata use -> the ScreenParameters
# field; DeckGeometry's fields keep their paper names.
PAPER_NAME_OF_FIELD = {
    "M": "M_em", "I": "I_em", "a": "a_em", "b": "b_em", "h": "h_em", "p": "p_em",
    **{n: n for n in ("alpha", "beta", "F", "f", "K_ax", "K_bx", "K_ay", "K_by",
                      "C_ax", "C_bx", "C_ay", "C_by")}}
_DECK_FIELDS = tuple(f.name for f in dataclasses.fields(DeckGeometry))


def screen_from_paper_names(values) -> ScreenParameters:
    """The empty screen from a mapping in the paper's names (the FMU's parameters, a table's
    screen record, a DEM configuration's [screen]); a missing key raises KeyError naming it."""
    return ScreenParameters(**{f: values[n] for f, n in PAPER_NAME_OF_FIELD.items()})


def deck_geometry_from(values) -> DeckGeometry:
    """The deck geometry from a mapping that holds its fields (a screen record)."""
    return DeckGeometry(**{k: values[k] for k in _DECK_FIELDS})


def paper_names_of_screen(empty: ScreenParameters, deck: DeckGeometry | None = None) -> dict:
    """The inverse of ``screen_from_paper_names`` (and of ``deck_geometry_from``)."""
    out = {n: getattr(empty, f) for f, n in PAPER_NAME_OF_FIELD.items()}
    if deck is not None:
        out.update({k: getattr(deck, k) for k in _DECK_FIELDS})
    return out
