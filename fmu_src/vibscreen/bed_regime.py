"""How the ore on the decks acts on the screen in Case 2, from how fast the decks move.

The DEM tables hold the ore's force at the runs' own motion: the decks thrown at 3-4 g,
the bed in flight for part of each period. At a standstill, in a start-up, a coast-down
or at a low drive speed the decks move far less, the bed cannot leave them and rides them
as mass. What decides is the throw number, the amplitude of the deck-normal acceleration
over g cos(beta):

- ``SteadyThrow``: at the upper deck's feed and discharge ends, of the screen's
  steady motion at the exciter's present speed (the linear model's closed form, the
  model the screen runs on but without the ore this module puts on it, so that the throw
  does not depend on the regime it sets). A rigid body's deck-normal displacement at a
  point s along AB from the cm's foot is n . u_cm + theta s, whatever the point's height.
  The decks reach that motion within their damping time (about 0.6 s); in a fast
  transient or a resonance crossing their own motion differs (there the throw is far
  below lift-off).
- ``RegimeLaw``: from the throw number (the two ends' mean), three shares. ``coupling``
  w: the share of the ore that acts through the DEM family (its mean force, the ore's
  weight, for that share); the rest, 1 - w, rides the decks as mass (its mass in the
  model, its weight in the load). ``pulsation`` p: the share of the family's oscillating
  force (the force less its mean) that acts; the bed in flight at a lower throw lands
  harder and more in step, so p may exceed 1. ``transport`` tau: the share of the
  family's outflow that is conveyed. At the law's first node all three are 0 (at rest
  nothing moves the ore: it rides, nothing leaves, the holdup grows with the feed); from
  ``dem_from`` on all are 1 (the tables as they are); between, the law's nodes, measured
  on a DEM run of the decks
  passing through (vibscreen.dem.transient, vibscreen.dem.regime_fit). The law's first
  node may lie below ``riding_below``: a bed that rides may still be conveyed (it slides).
  So the load is

      F = w mean_F(m) + p (F(phase, m) - mean_F(m)) + (1 - w) m (g and the decks' motion)

  whose mean is the weight of the ore at every throw.
"""
from __future__ import annotations

import bisect
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["REGIME_NAMES", "RegimeLaw", "SteadyThrow", "steady_throw_numbers",
           "deck_end_positions", "speed_shares", "throws_increase", "SAME_THROW_REL"]

G = 9.81
# ore_regime's values: 0 the exciter at rest, 1 the bed riding the decks (w = 0),
# 2 between (0 < w < 1), 3 the DEM tables as they are (w = 1)
REGIME_NAMES = ("standstill", "riding the decks", "transition", "DEM")


def deck_end_positions(screen, deck_c: float, deck_d: float) -> tuple[float, float]:
    """The upper deck's feed and discharge ends along AB from the cm's foot (m): beyond B
    by c, beyond A by d."""
    return screen.b + deck_c, -(screen.a + deck_d)


class SteadyThrow:
    """The throw numbers at given points along AB of a model's steady motion, at any
    exciter speed: the deck-normal response as a sum over the model's six poles,
    sum_k g_k / (i omega - lambda_k) (the state-space form's eigen-decomposition, taken once),
    so that a drive whose speed changes at every step does not solve the model at every
    step (a 3 x 3 complex solve costs about 20 us in numpy, the sum 2-3 us)."""

    def __init__(self, model, ends):
        n = 3
        Minv = np.linalg.inv(model.M)
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ model.K, -Minv @ model.C]])
        B = np.concatenate([np.zeros(n), Minv @ model.force_direction])
        lam, V = np.linalg.eig(A)
        inB = np.linalg.solve(V, B)
        beta = model.params.beta
        self._poles = [complex(v) for v in lam]
        self._residues = []
        for s in ends:
            c = np.array([-math.sin(beta), math.cos(beta), s, 0.0, 0.0, 0.0])
            self._residues.append([complex(v) for v in (c @ V) * inB])
        self._g_cos_beta = G * math.cos(beta)

    def __call__(self, force_n: float, omega: float) -> tuple[float, float]:
        """(feed, discharge) throw numbers under an exciter force of amplitude ``force_n``
        at ``omega`` (rad/s)."""
        if omega == 0.0 or force_n == 0.0:
            return 0.0, 0.0
        s = 1j * omega
        poles = self._poles
        scale = force_n * omega * omega / self._g_cos_beta
        return tuple(scale * abs(sum(g / (s - lam) for g, lam in zip(res, poles)))
                     for res in self._residues)


def steady_throw_numbers(model, force_n: float, omega: float, ends) -> tuple[float, float]:
    """(feed, discharge) throw numbers of the steady motion under an exciter force of
    amplitude ``force_n`` at ``omega`` (rad/s) on ``model`` (linear)."""
    return SteadyThrow(model, ends)(force_n, omega)


# the pulsation share may exceed 1 (a bed landing in step), up to this
PULSATION_MAX = 3.0

# A throw within this share of a run's own counts as that run's: the FMU's exciters give
# a run's force as F or as m_e omega^2 (m_e = F / omega^2), equal but in the last bits.
SAME_THROW_REL = 1e-9


def throws_increase(speed_throws, family_throw: float) -> bool:
    """Whether the speed runs' throws (slowest first) and the family's increase with the
    speed, so that the throw tells the runs apart (``speed_shares``)."""
    nodes = list(speed_throws) + [family_throw]
    return all(b > a for a, b in zip(nodes, nodes[1:]))


def speed_shares(throw: float, speed_throws, family_throw: float) -> tuple:
    """Each speed run's share of the force at this throw number (dem_replay.
    DemTableFamily): linear in the throw between neighbouring runs, the speed runs at
    ``speed_throws`` (slowest first) and the family's at ``family_throw``; below the
    slowest run its force alone, from the family's throw on the family's alone (within
    SAME_THROW_REL: its runs alone, bitwise). The throws must increase with the speed."""
    nodes = list(speed_throws) + [family_throw]
    if not throws_increase(speed_throws, family_throw):
        raise ValueError(f"throw numbers {nodes} of the speed runs and the family are not "
                         "increasing with the speed: the force cannot be placed between "
                         "them by the throw")
    out = [0.0] * len(speed_throws)
    if not out or throw >= family_throw * (1.0 - SAME_THROW_REL):
        return tuple(out)
    if throw <= nodes[0]:
        out[0] = 1.0
        return tuple(out)
    k = next(i for i in range(len(nodes) - 1) if nodes[i] <= throw < nodes[i + 1])
    u = (throw - nodes[k]) / (nodes[k + 1] - nodes[k])
    out[k] = 1.0 - u
    if k + 1 < len(out):
        out[k + 1] = u
    return tuple(out)


@dataclass(frozen=True)
class RegimeLaw:
    """w (coupling), p (pulsation) and tau (transport) against the throw number
    (piecewise linear on ``throws``, increasing, from ``riding_below``, where all are 0,
    to ``dem_from``, where all are 1)."""

    throws: tuple
    coupling: tuple
    pulsation: tuple
    transport: tuple
    source: str = "<memory>"
    # the family's runs at other speeds the law was fitted against (its shares are of the
    # force placed between them by the throw, dem_replay.DemTableFamily): a law fitted
    # without them would count their stronger pulsation twice
    speed_tables: tuple = ()

    def __post_init__(self):
        n = len(self.throws)
        if n < 2 or not len(self.coupling) == len(self.pulsation) == len(self.transport) == n:
            raise ValueError(f"{self.source}: a regime law needs at least 2 nodes, each with "
                             f"a coupling, a pulsation and a transport; got {n}, "
                             f"{len(self.coupling)}, {len(self.pulsation)}, "
                             f"{len(self.transport)}")
        if any(b <= a for a, b in zip(self.throws, self.throws[1:])) or self.throws[0] < 0:
            raise ValueError(f"{self.source}: throw numbers {list(self.throws)}: expected "
                             "increasing values >= 0")
        for name, col, top in (("coupling", self.coupling, 1.0),
                               ("pulsation", self.pulsation, PULSATION_MAX),
                               ("transport", self.transport, 1.0)):
            if col[0] != 0.0 or col[-1] != 1.0 or any(not 0.0 <= v <= top for v in col):
                raise ValueError(f"{self.source}: {name} {list(col)}: expected values in "
                                 f"[0, {top:g}] from 0 at the first node to 1 at the last")

    @property
    def riding_below(self) -> float:
        """The largest throw at which the bed still rides (w below RIDING_SHARE)."""
        ride = [t for t, w in zip(self.throws, self.coupling) if w < self.RIDING_SHARE]
        return max(ride)

    @property
    def dem_from(self) -> float:
        return self.throws[-1]

    def _at_runs_throw(self, throw: float) -> bool:
        return throw >= self.throws[-1] * (1.0 - SAME_THROW_REL)

    def at(self, throw: float) -> tuple[float, float, float]:
        """(w, p, tau) at this throw number (a node's own within SAME_THROW_REL of it: a
        run at another speed sits on one, its throw computed with other roundings)."""
        if throw <= self.throws[0]:
            return 0.0, 0.0, 0.0
        if self._at_runs_throw(throw):
            return 1.0, 1.0, 1.0
        k = bisect.bisect_left(self.throws, throw)
        for j in (k - 1, k):
            if 0 <= j < len(self.throws) and abs(throw - self.throws[j]) <= (
                    SAME_THROW_REL * self.throws[j]):
                return self.coupling[j], self.pulsation[j], self.transport[j]
        return tuple(float(np.interp(throw, self.throws, col))
                     for col in (self.coupling, self.pulsation, self.transport))

    # below this coupling the bed is said to ride the decks (ore_regime 1)
    RIDING_SHARE = 0.05

    def regime(self, speed_rad_s: float, throw: float) -> int:
        """ore_regime at this speed and throw: 0 at rest, 1 riding (w below RIDING_SHARE),
        3 from the runs' throw on, 2 between."""
        if speed_rad_s == 0.0:
            return 0
        if self._at_runs_throw(throw):
            return 3
        w, p, _ = self.at(throw)
        if w == 1.0 and p == 1.0:
            return 3      # the runs' force as it is (between runs at two speeds: placed by the throw)
        return 1 if w < self.RIDING_SHARE else 2

    @classmethod
    def from_file(cls, path) -> "RegimeLaw":
        path = Path(path)
        try:
            raw = json.loads(path.read_text(encoding="utf-8"))
            speeds = raw.get("speed_tables", [])
            if not (isinstance(speeds, list) and all(isinstance(t, str) for t in speeds)):
                raise ValueError(f"speed_tables = {speeds!r}: expected a list of table names")
            return cls(*(tuple(float(v) for v in raw[k]) for k in (
                "throw_numbers", "coupling", "pulsation", "transport")), str(path),
                tuple(speeds))
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(f"regime law {path}: {e}") from None

    def to_dict(self) -> dict:
        return dict(throw_numbers=list(self.throws), coupling=list(self.coupling),
                    pulsation=list(self.pulsation), transport=list(self.transport),
                    speed_tables=list(self.speed_tables))
