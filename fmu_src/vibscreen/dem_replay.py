"""The replay of DEM force tables a running screen applies: one table by exciter phase,
rescaled to the machine's dem_scale (``DemTableReplay``), and a family of tables at
several feeds at the ore holdup on the decks (``DemTableFamily``); the per-substep loop is
the kernel's (kernel.TableReplay, FamilyForce)."""
from __future__ import annotations

import math

import numpy as np

from .dem_table import TableError
from .native import kernel

__all__ = ["DemTableReplay", "DemTableFamily"]


class DemTableReplay:
    """A table as a running screen applies it: by exciter phase, rescaled to dem_scale.

    The table is replayed by exciter phase, so that a run-up or another speed meets the
    ore's force at the same point of the exciter's turn: the table's own time is
    phase / Omega_table, with Omega_table = 2 pi f of the table's excitation (the table's
    force_at applies its exciter angle at t = 0). Forces are rescaled from the table's
    dem_scale to ``scale``.

    ``force_at_phase`` is one value (one step's substeps); ``force`` takes arrays (a
    plan needs thousands of values at once). The table's replay is periodic linear
    interpolation between samples stamped at interval centres (the format's convention),
    so the samples are read back with force_at at those centres and the same
    interpolation is done on arrays. At construction the array replay is checked against
    force_at at 257 times spread over two periods of the table; if they differ by more
    than round-off the scalar loop is used instead.
    """

    def __init__(self, table, scale: float):
        self.table = table
        table_scale = float(table.metadata["dem_scale"])
        self.factor = float(scale) / table_scale
        self.scale = float(scale)
        self.omega_table = 2.0 * math.pi * float(table.frequency_hz)
        self._inv_omega = 1.0 / self.omega_table
        self._vectorised = self._build_arrays()
        # the same replay in the kernel, where a step's substeps read it
        self.kernel = kernel.TableReplay(*table.replay_samples(), self._inv_omega, self.factor)

    def family(self) -> "DemTableFamily":
        """This table alone as a family (its force scaled with the holdup)."""
        return DemTableFamily([self], source=str(self.table.source))

    @property
    def holdup_kg(self) -> float:
        """Ore on the decks in the table's steady window (its simulated size classes),
        rescaled to the machine (slice mass x scale)."""
        return self.scale * _metadata_number(self.table, ("loop", "mean_ore_mass_kg"))

    @property
    def feed_kg_s(self) -> float:
        """The run's feed of its simulated size classes, rescaled to the machine."""
        return self.scale * _metadata_number(self.table, ("run", "feed_kg_s"))

    @property
    def simulated_share(self) -> float:
        """The mass share of the whole feed (Table 1's classes) that the run simulated."""
        try:
            feed = self.table.metadata["run"]["config_values"]["feed"]
            simulated = {float(d) for d in self.table.metadata["run"]["size_classes_mm"]}
            share = dict(zip((float(d) for d in feed["diameters_mm"]),
                             (float(p) for p in feed["mass_percent"])))
            total = sum(share.values())
            value = sum(p for d, p in share.items() if d in simulated) / total
        except (KeyError, TypeError, ValueError, ZeroDivisionError, AttributeError):
            raise TableError(f"{self.table.source}: metadata run.config_values.feed and "
                             "run.size_classes_mm are missing or malformed: the share of the "
                             "feed the run simulated is unknown") from None
        if not 0.0 < value <= 1.0:
            raise TableError(f"{self.table.source}: the run simulated {value!r} of the feed; "
                             "expected a share in (0, 1]")
        return value

    def _build_arrays(self) -> bool:
        t = self.table
        h = float(t.sample_interval_s)
        n = int(round(float(t.period_total_s) / h))
        shift = float(t.exciter_angle_at_t0_rad) / self.omega_table
        self._offset = 0.5 * h + shift            # first sample: half an interval in
        self._inv_h = 1.0 / h
        self._n = n
        samples = getattr(t, "samples", None)
        if samples is not None:
            # a DemForceTable's nodes are its own sample times: its samples are the values
            self._samples = samples()
        else:
            nodes = self._offset + h * np.arange(n)
            self._samples = np.array([t.force_at(x) for x in nodes.tolist()], dtype=float)
        probe = np.linspace(-0.3, 2.3, 257) * float(t.period_total_s) + 0.1234 * h
        want = np.array([t.force_at(x) for x in probe.tolist()], dtype=float)
        got = self._interp(probe)
        scale = max(float(np.abs(want).max()), 1e-300)
        return bool(np.abs(got - want).max() <= 1e-12 * scale)

    def _interp(self, t_table: np.ndarray) -> np.ndarray:
        u = (t_table - self._offset) * self._inv_h
        i = np.floor(u)
        w = (u - i)[:, None]
        i = i.astype(np.int64) % self._n
        j = i + 1
        j[j == self._n] = 0
        f = self._samples
        return f[i] + w * (f[j] - f[i])

    def force(self, phase) -> np.ndarray:
        """(N, 3) forces (N, N, N m, model frame) at exciter phases (rad)."""
        ph = np.atleast_1d(np.asarray(phase, dtype=float))
        t_table = ph * self._inv_omega
        if self._vectorised:
            out = self._interp(t_table)
        else:
            force_at = self.table.force_at
            out = np.array([force_at(x) for x in t_table.tolist()],
                           dtype=float).reshape(-1, 3)
        if self.factor != 1.0:
            out *= self.factor
        return out

    def force_at_phase(self, phase: float) -> tuple:
        """(F_x, F_y, M) at one exciter phase, plain floats."""
        f0, f1, f2 = self.table.force_at(phase * self._inv_omega)
        k = self.factor
        return (f0 * k, f1 * k, f2 * k)

    def mean_force(self) -> np.ndarray:
        return self.factor * np.asarray(self.table.mean_force(), dtype=float)


def _metadata_number(table, keys) -> float:
    node = table.metadata
    try:
        for k in keys:
            node = node[k]
        value = float(node)
    except (KeyError, TypeError, ValueError):
        raise TableError(f"{table.source}: metadata {'.'.join(keys)} is missing or not a "
                         "number") from None
    if not (math.isfinite(value) and value > 0):
        raise TableError(f"{table.source}: metadata {'.'.join(keys)} = {value!r}; expected a "
                         "positive number")
    return value


class DemTableFamily:
    """DEM tables of one set-up run at several feed rates, and the ore force at any ore
    holdup between them (Case 2 in a plant, where the load follows the feeder).

    Each member is a replay (``DemTableReplay``) with the ore its run held on the decks in
    its steady window (``holdup_kg``, the simulated size classes, full machine) at its feed
    (``feed_kg_s``, the same classes). The empty deck is the zero member: no ore, no force.
    The force at a holdup m is the linear interpolation, at the same exciter phase, between
    the two members whose holdups bracket m:

        F(phase, m) = (1 - w) F_i(phase) + w F_j(phase),  w = (m - m_i) / (m_j - m_i)

    so it is each member's force exactly at that member's holdup, and goes to zero with the
    ore at an empty deck (F = (m / m_1) F_1 below the lightest member). Above the heaviest
    member it is that member's force scaled by m / m_last (the weight, and to first order
    the dynamic force, grow with the ore on the decks); ``beyond_largest`` says so, for the
    caller to warn once. ``weights`` is the one weighting of the members, used for the
    force (scalar or per-element holdups) and by the products (vibscreen.products).

    A single table whose metadata lacks its run's holdup or feed is a family that cannot
    follow a holdup (``fixed_reason`` says why): its own force, whatever the holdup.

    ``speed_members``: steady runs of the same set-up at other drive speeds (a variable-
    speed drive), each at one feed. Its share lambda_k of the force at this speed is set by
    the caller (``set_speed_shares``: vibscreen.simulation, from the throw numbers,
    bed_regime.speed_shares); the runs at the family's own speed take the rest:

        F(phase, m) = (1 - sum lambda_k) F_family(phase, m) + sum lambda_k (m / M_k) F_k(phase)

    so it is each speed run's force exactly at its holdup with its share 1, and the
    family's as above with every share 0 (the weights are then the same numbers). A speed
    run alone follows the holdup as a one-table family does (through zero). The weights
    list has one entry per member of ``all_members`` (the family's, then the speed runs').
    The shares are state: a family with speed runs serves one simulation (and its
    products), as vibscreen.interface loads one for each.
    """

    # A holdup within this of the heaviest run's is that run's: the mass of its own steady
    # window scatters by more (+-3 %), and a feed a few ppm above the run's is not beyond it.
    BEYOND_REL_TOL = 1e-3

    def __init__(self, members, source: str = "<memory>", reference: int = 0,
                 speed_members=()):
        if not members:
            raise TableError(f"{source}: a family needs at least one table")
        self.source = source
        self.reference = members[reference]
        self.fixed_reason = None
        self.speed_members = ()
        self._speed_shares = ()
        # how the ore acts away from the runs' throw (bed_regime.RegimeLaw), if the
        # family has one (families.toml)
        self.regime_law = None
        try:
            laws = [(r.holdup_kg, r.feed_kg_s, r.simulated_share) for r in members]
        except TableError as e:
            if len(members) > 1:
                raise
            # one table without its run's holdup, feed or feed composition: its force as
            # it is, held
            self.fixed_reason = str(e)
            if speed_members:
                raise TableError(f"{source}: speed runs need a family that follows the "
                                 f"holdup ({e})")
            self.members = self.all_members = tuple(members)
            self.holdups_kg = self.feeds_kg_s = ()
            self.simulated_share = None
            self.kernel = kernel.FamilyForce([m.kernel for m in self.members])
            self._weights_at = (math.nan, None)
            self._force_at = (None, None)
            return
        order = sorted(range(len(members)), key=lambda k: laws[k][0])
        members = [members[k] for k in order]
        laws = [laws[k] for k in order]
        for a, b, la, lb in zip(members, members[1:], laws, laws[1:]):
            if not (lb[0] > la[0] and lb[1] > la[1]):
                raise TableError(
                    f"{source}: the steady holdup must grow with the feed; "
                    f"{a.table.source} holds {la[0]:.1f} kg at {la[1]:.3f} kg/s "
                    f"and {b.table.source} {lb[0]:.1f} kg at {lb[1]:.3f} kg/s")
        shares = {round(law[2], 12) for law in laws}
        if len(shares) != 1:
            raise TableError(f"{source}: the runs simulated different shares of the feed "
                             f"{sorted(shares)}; a family shares its set-up but the feed")
        freqs = {round(r.table.frequency_hz, 9) for r in members}
        if len(freqs) != 1:
            raise TableError(f"{source}: the tables were run at different frequencies {freqs}")
        self.members = tuple(members)
        self.holdups_kg = tuple(law[0] for law in laws)
        self.feeds_kg_s = tuple(law[1] for law in laws)
        self.simulated_share = laws[0][2]
        self._nodes_kg = (0.0,) + self.holdups_kg
        self._nodes_array = np.array(self._nodes_kg)
        self.speed_members = self._checked_speed_members(speed_members, freqs.pop())
        self._speed_shares = (0.0,) * len(self.speed_members)
        self.all_members = self.members + self.speed_members
        self.kernel = kernel.FamilyForce([m.kernel for m in self.all_members])
        self._weights_at = (math.nan, None)      # the last holdup asked for and its weights
        self._force_at = (None, None)            # the last (phase, holdup, held, share), its force

    def _checked_speed_members(self, speed_members, family_hz: float) -> tuple:
        """The speed runs, slowest first, each checked against the family: its own
        holdup and feed, the family's share of the feed, another speed than the family's
        and than each other's."""
        out = []
        for r in speed_members:
            try:
                own = (r.holdup_kg, r.feed_kg_s, r.simulated_share)
            except TableError as e:
                raise TableError(f"{self.source}: speed run {r.table.source}: {e}") from None
            if round(own[2], 12) != round(self.simulated_share, 12):
                raise TableError(f"{self.source}: speed run {r.table.source} simulated "
                                 f"{own[2]!r} of the feed, the family {self.simulated_share!r}"
                                 ": a speed run shares the family's set-up but the speed")
            f = float(r.table.frequency_hz)
            if any(abs(f - g) <= 1e-9 * g for g in [family_hz] + [
                    float(o.table.frequency_hz) for o in out]):
                raise TableError(f"{self.source}: speed run {r.table.source} was run at "
                                 f"{f:g} Hz, a speed the family already has")
            out.append(r)
        return tuple(sorted(out, key=lambda r: r.table.frequency_hz))

    @property
    def speed_shares(self) -> tuple:
        """Each speed run's share of the force now (``set_speed_shares``)."""
        return self._speed_shares

    def set_speed_shares(self, shares) -> None:
        """Each speed run's share lambda_k of the force (the family's runs get 1 - sum)."""
        shares = tuple(float(x) for x in shares)
        if len(shares) != len(self.speed_members) or not all(
                0.0 <= x <= 1.0 for x in shares) or not sum(shares) <= 1.0 + 1e-12:
            raise ValueError(f"speed shares {list(shares)} are invalid: expected "
                             f"{len(self.speed_members)} shares in [0, 1] summing to at most 1")
        if shares != self._speed_shares:
            self._speed_shares = shares
            self._weights_at = (math.nan, None)
            self._force_at = (None, None)

    def family(self) -> "DemTableFamily":
        return self

    @property
    def reference_holdup_kg(self) -> float:
        return 0.0 if self.fixed_reason is not None else self.reference.holdup_kg

    @property
    def largest_holdup_kg(self) -> float:
        return self.holdups_kg[-1]

    def beyond_largest(self, holdup_kg: float) -> bool:
        return (bool(self.holdups_kg)
                and holdup_kg > self.holdups_kg[-1] * (1.0 + self.BEYOND_REL_TOL))

    def weights(self, holdup_kg: float) -> list[float]:
        """Each member's weight at this holdup: the hat functions of linear interpolation
        on the nodes (0, m_1, ..., m_last), the last member's growing as m / m_last beyond.
        (The last holdup's are kept: a step asks for them at every substep readout.)"""
        if holdup_kg == self._weights_at[0]:
            return self._weights_at[1]
        out = self._weights(holdup_kg)
        self._weights_at = (holdup_kg, out)
        return out

    def _weights(self, holdup_kg: float) -> list[float]:
        return self._with_speed_runs(self._family_weights(holdup_kg), holdup_kg)

    def _with_speed_runs(self, family_weights: list, m) -> list:
        """The family's runs' weights (at one holdup or an array of them) with the speed
        runs' shares: theirs lambda_k m / M_k, the family's times 1 - sum lambda_k."""
        if not self.speed_members:
            return family_weights
        shares = self._speed_shares
        rest = 1.0 - sum(shares)
        out = family_weights if rest == 1.0 else [rest * w for w in family_weights]
        return out + [lam * m / r.holdup_kg for lam, r in zip(shares, self.speed_members)]

    def _family_weights(self, holdup_kg: float) -> list[float]:
        """The weights of the runs at the family's own speed."""
        if not self.holdups_kg:
            return [1.0]
        m, nodes = holdup_kg, self._nodes_kg
        out = []
        for k in range(1, len(nodes)):
            lo, at = nodes[k - 1], nodes[k]
            if lo < m <= at:
                w = (m - lo) / (at - lo)
            elif k + 1 < len(nodes):
                hi = nodes[k + 1]
                w = (hi - m) / (hi - at) if at < m < hi else 0.0
            else:
                w = m / at if m > at else 0.0
            out.append(w)
        return out

    def _weights_array(self, m: np.ndarray) -> list:
        """``weights`` for an array of holdups, by the same expressions."""
        return self._with_speed_runs(self._family_weights_array(m), m)

    def _family_weights_array(self, m: np.ndarray) -> list:
        if not self.holdups_kg:
            return [np.ones(m.size)]
        nodes = self._nodes_array
        out = []
        for k in range(1, nodes.size):
            lo, at = nodes[k - 1], nodes[k]
            w = np.where((m > lo) & (m <= at), (m - lo) / (at - lo), 0.0)
            if k + 1 < nodes.size:
                hi = nodes[k + 1]
                w = np.where((m > at) & (m < hi), (hi - m) / (hi - at), w)
            else:
                w = np.where(m > at, m / at, w)
            out.append(w)
        return out

    def force(self, phase, holdup_kg) -> np.ndarray:
        """(N, 3) forces at exciter phases, for one holdup (held over a step) or one holdup
        per phase (a plan's steps)."""
        n = np.size(phase)
        out = np.zeros((n, 3))
        if np.ndim(holdup_kg) == 0:
            for member, w in zip(self.all_members, self.weights(float(holdup_kg))):
                if w:
                    out += w * member.force(phase)
            return out
        for member, w in zip(self.all_members,
                             self._weights_array(np.asarray(holdup_kg, dtype=float))):
            if w.any():
                out += w[:, None] * member.force(phase)
        return out

    def force_at_phase(self, phase: float, holdup_kg: float, held=(0.0, 0.0, 0.0),
                       share: float = 1.0) -> tuple:
        """(F_x, F_y, M) at one exciter phase and holdup, times ``share``, plus the forces
        ``held`` (3 numbers): plain floats. (The last one is kept: a step's start reads the
        force its previous step's end read.)"""
        key = (phase, holdup_kg, held, share)
        if key != self._force_at[0]:
            self._force_at = (key, self.kernel.forces([phase], self.weights(holdup_kg), held,
                                                      share)[0])
        return self._force_at[1]

    def forces_at_phases(self, phases: list, holdup_kg: float, held, share: float = 1.0) -> list:
        """(F_x, F_y, M) at each of a step's exciter phases for the holdup held over it,
        times ``share`` (vibscreen.bed_regime's pulsation), plus the forces ``held`` (3
        numbers): the kernel's loop."""
        return self.kernel.forces(phases, self.weights(holdup_kg), held, share)

    def mean_force(self, holdup_kg) -> np.ndarray:
        """The mean force at one holdup (3,), or at each of an array of them (N, 3)."""
        if np.ndim(holdup_kg) == 0:
            out = np.zeros(3)
            for member, w in zip(self.all_members, self.weights(float(holdup_kg))):
                if w:
                    out = out + w * member.mean_force()
            return out
        m = np.asarray(holdup_kg, dtype=float)
        out = np.zeros((m.size, 3))
        for member, w in zip(self.all_members, self._weights_array(m)):
            out += w[:, None] * member.mean_force()
        return out
