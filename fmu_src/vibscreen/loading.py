"""Case 1: the ore moves with the screen, so it is added to the rigid body.

Equations (1a)-(1f) of the paper turn DEM particles into the ore's mass, inertia and
centre of mass; equations (2a)-(2g) combine ore and empty screen into the loaded body.
``BedMass`` is the same ore kept apart, described from the empty screen's cm: what a
simulation whose coordinates stay the empty screen's adds to its mass matrix (ore whose
amount changes while the screen runs).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .parameters import DeckGeometry, ParameterError, ScreenParameters

__all__ = ["OreProperties", "BedMass", "CarriedOre", "ore_from_particles", "loaded_screen",
           "reference_loaded_screen", "TABLE4_ORE"]

PARTICLE_INERTIA_FACTORS = {
    # (1d) as printed uses m r^2; a solid sphere about its centre has (2/5) m r^2.
    "solid_sphere": 0.4,
    "paper": 1.0,
}


@dataclass(frozen=True)
class OreProperties:
    """Ore on the decks as one rigid body (full machine, i.e. already scaled).

    M_ore: kg; I_ore: kg m2 about the ore's own cm; a_ore: m along AB from support A to
    the foot of the ore's cm; h_ore: m of the ore's cm above the line AB.
    """

    M_ore: float
    I_ore: float
    a_ore: float
    h_ore: float

    def __post_init__(self):
        for name in ("M_ore", "I_ore", "a_ore", "h_ore"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ParameterError(name, value, "a finite number")
        if self.M_ore <= 0.0:
            raise ParameterError("M_ore", self.M_ore, "a positive mass (kg)")
        if self.I_ore < 0.0:
            raise ParameterError("I_ore", self.I_ore, "a non-negative inertia (kg m2)")


# Table 4 of the paper: the ore of the reference run (full machine).
TABLE4_ORE = OreProperties(M_ore=3524.2, I_ore=20366.0, a_ore=3.0184, h_ore=-0.1881)


def ore_from_particles(mass_kg, radius_m, x_dem_m, y_dem_m, empty: ScreenParameters,
                       deck: DeckGeometry, *, scale: float = 1.0,
                       particle_inertia: str = "solid_sphere") -> OreProperties:
    """Equations (1a)-(1f): ore properties from particles in the DEM frame.

    ``x_dem_m`` runs from the feed end toward the discharge end, ``y_dem_m`` up from the
    floor. ``scale`` multiplies mass and inertia (12 for the paper's 1/12 slice).
    ``particle_inertia`` chooses each particle's own inertia in (1d): "solid_sphere"
    (2/5 m r^2, the default) or "paper" (m r^2, as printed).
    """
    m = np.asarray(mass_kg, dtype=float)
    r = np.asarray(radius_m, dtype=float)
    x = np.asarray(x_dem_m, dtype=float)
    y = np.asarray(y_dem_m, dtype=float)
    if not (m.shape == r.shape == x.shape == y.shape) or m.ndim != 1 or m.size == 0:
        raise ValueError("mass, radius, x and y must be 1-D arrays of one non-zero length; "
                         f"got shapes {m.shape}, {r.shape}, {x.shape}, {y.shape}")
    for name, arr in (("mass_kg", m), ("radius_m", r), ("x_dem_m", x), ("y_dem_m", y)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} has non-finite values at indices "
                             f"{np.flatnonzero(~np.isfinite(arr))[:5].tolist()}")
    if np.any(m <= 0) or np.any(r <= 0):
        raise ValueError("particle masses and radii must be positive")
    if particle_inertia not in PARTICLE_INERTIA_FACTORS:
        raise ValueError(f"particle_inertia = {particle_inertia!r}; expected one of "
                         f"{sorted(PARTICLE_INERTIA_FACTORS)}")
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale = {scale!r}; expected a positive finite factor")

    total = m.sum()                                             # (1a)
    x_cm = (m * x).sum() / total                                # (1b)
    y_cm = (m * y).sum() / total                                # (1c)
    own = PARTICLE_INERTIA_FACTORS[particle_inertia] * m * r ** 2
    inertia = (own + m * ((x - x_cm) ** 2 + (y - y_cm) ** 2)).sum()   # (1d)
    cos_b = math.cos(empty.beta)
    a_ore = empty.a + empty.b + deck.c - x_cm / cos_b           # (1e)
    # (1f): y_msh,low is the lower deck's height under the ore's cm (the deck descends
    # from the feed end at beta). The paper divides the vertical gap by cos(beta).
    y_low = deck.y_m_inf - x_cm * math.tan(empty.beta)
    h_ore = (y_cm - y_low) / cos_b - (deck.h_m_inf - empty.h)
    return OreProperties(M_ore=scale * total, I_ore=scale * inertia, a_ore=a_ore, h_ore=h_ore)


def loaded_screen(empty: ScreenParameters, ore: OreProperties) -> ScreenParameters:
    """Equations (2a)-(2g): the empty screen with the ore added as a rigid body."""
    M = empty.M + ore.M_ore                                                    # (2a)
    a = (empty.M * empty.a + ore.M_ore * ore.a_ore) / M                        # (2b)
    b = empty.a + empty.b - a                                                  # (2c)
    h = (empty.M * empty.h + ore.M_ore * ore.h_ore) / M                        # (2d)
    I = (empty.I + ore.I_ore
         + empty.M * ((empty.h - h) ** 2 + (empty.a - a) ** 2)
         + ore.M_ore * ((ore.h_ore - h) ** 2 + (ore.a_ore - a) ** 2))          # (2e)
    # (2f)-(2g): the exciter's line of action is fixed to the body; d_tilde = (p + h) /
    # tan(alpha) - a locates where it crosses AB, so p follows the cm when the cm moves:
    # p = (d_tilde + a_new) tan(alpha) - h_new. Multiplied out, it divides by nothing, so
    # a line of action along AB (alpha = 0 or pi, where d_tilde is at infinity) is fine.
    p = empty.p + empty.h - h + (a - empty.a) * math.tan(empty.alpha)          # (2f)-(2g)
    return empty.replace(M=M, I=I, a=a, b=b, h=h, p=p)


@dataclass(frozen=True)
class BedMass:
    """Ore moving with the screen, from the empty screen's cm: its mass (kg), its own cm
    at (r_x, r_y) from the empty screen's (model frame, m) and its inertia about its own
    cm (kg m2).

    In the coordinates q = (x, y, theta) of the empty screen's cm, a point mass at r moves
    with (x' - theta' r_y, y' + theta' r_x), so the bed adds

        m ((1, 0, -r_y), (0, 1, r_x), (-r_y, r_x, r_x^2 + r_y^2)) + diag(0, 0, J)

    to the mass matrix (at theta = 0: turned by theta the arm changes by theta |r|, some
    1e-3 of it, and the centripetal force theta'^2 m |r| is below 1e-4 of the bed's weight)
    and its weight (0, -m g, -m g r_x) to the load: the empty screen's equilibrium, from
    which q counts, does not carry it.
    """

    mass_kg: float
    r_x_m: float
    r_y_m: float
    inertia_kg_m2: float

    @classmethod
    def of_ore(cls, empty: ScreenParameters, ore: OreProperties) -> "BedMass":
        """The ore of Table 4's form (a_ore from support A along AB, h_ore above AB) on
        the empty screen: its cm is a_ore - a along AB and h_ore - h normal to it from
        the empty screen's."""
        cb, sb = math.cos(empty.beta), math.sin(empty.beta)
        along, up = ore.a_ore - empty.a, ore.h_ore - empty.h
        return cls(ore.M_ore, along * cb - up * sb, along * sb + up * cb, ore.I_ore)

    def with_mass(self, mass_kg: float) -> "BedMass":
        """The same bed's shape holding another mass: position and radius of gyration kept."""
        return BedMass(mass_kg, self.r_x_m, self.r_y_m,
                       self.inertia_kg_m2 * (mass_kg / self.mass_kg) if self.mass_kg else 0.0)

    def mass_matrix(self) -> np.ndarray:
        m, rx, ry = self.mass_kg, self.r_x_m, self.r_y_m
        return np.array([[m, 0.0, -m * ry], [0.0, m, m * rx],
                         [-m * ry, m * rx, m * (rx * rx + ry * ry) + self.inertia_kg_m2]])

    def weight(self, g: float) -> tuple:
        """Its weight as a force and moment at the empty screen's cm (N, N, N m)."""
        w = self.mass_kg * g
        return (0.0, -w, -w * self.r_x_m)


@dataclass(frozen=True)
class CarriedOre:
    """Ore that moves with the screen in proportion to another holdup: the size classes a
    Case 2 family's DEM runs did not simulate, ``kg_per_holdup_kg`` of them for every kg of
    the simulated ore on the decks (the feed's composition), placed as ``shape`` (a
    BedMass: where its cm sits and its radius of gyration; its own mass is a scale only)."""

    shape: BedMass
    kg_per_holdup_kg: float

    def at(self, holdup_kg: float) -> BedMass:
        return self.shape.with_mass(self.kg_per_holdup_kg * holdup_kg)


def reference_loaded_screen() -> ScreenParameters:
    """The reference screen loaded with Table 4's ore (Case 1): Table 4's M, I, a, b, h, p."""
    from .parameters import reference_empty_screen
    return loaded_screen(reference_empty_screen(), TABLE4_ORE)
