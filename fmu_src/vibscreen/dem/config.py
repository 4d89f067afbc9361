"""One DEM run's configuration: read from TOML, validated, with derived quantities.

Every number of the LIGGGHTS input comes from here; the input deck is rendered from it
(input_deck.py), so a run is repeatable from the configuration file alone.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..parameters import paper_names_of_screen, reference_deck_geometry, reference_empty_screen
from .geometry import DECK_TOPS, DeckSpec, SlotPattern, slot_pattern
from .motion_history import HistoryError, MotionHistory, read_history

__all__ = ["ConfigError", "SizeClass", "MotionHarmonic", "DemConfig", "load_config", "read_raw",
           "merged", "changed_keys", "RUN_CONTROL_KEYS"]


class ConfigError(ValueError):
    """A configuration value is missing or outside what the pipeline can use."""


def _get(table: dict, key: str, where: str, kind=float, positive: bool = False,
         allow_zero: bool = False):
    if key not in table:
        raise ConfigError(f"[{where}] is missing '{key}'")
    value = table[key]
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"[{where}] {key} = {value!r}; expected a number")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"[{where}] {key} = {value!r}; expected a finite number")
        if positive and not (value > 0 or (allow_zero and value == 0)):
            raise ConfigError(f"[{where}] {key} = {value!r}; expected a "
                              f"{'non-negative' if allow_zero else 'positive'} number")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"[{where}] {key} = {value!r}; expected an integer")
        if positive and value <= 0:
            raise ConfigError(f"[{where}] {key} = {value!r}; expected a positive integer")
    elif kind is str:
        if not isinstance(value, str) or not value:
            raise ConfigError(f"[{where}] {key} = {value!r}; expected a non-empty string")
    return value


@dataclass(frozen=True)
class SizeClass:
    diameter_m: float
    mass_fraction: float  # of the paper's full feed


@dataclass(frozen=True)
class MotionHarmonic:
    """One harmonic of the deck motion about the screen's cm, in the DEM frame and the
    form LIGGGHTS' viblin uses: u(t) = amplitude cos(order Omega t + phase)."""
    order: int
    x_amplitude_m: float
    x_phase_rad: float
    y_amplitude_m: float
    y_phase_rad: float
    theta_amplitude_rad: float      # counter-clockwise about +z_dem
    theta_phase_rad: float

    def scaled(self, sx: float, sy: float, stheta: float) -> "MotionHarmonic":
        return MotionHarmonic(self.order, sx * self.x_amplitude_m, self.x_phase_rad,
                              sy * self.y_amplitude_m, self.y_phase_rad,
                              stheta * self.theta_amplitude_rad, self.theta_phase_rad)

    def as_dict(self) -> dict:
        return dict(order=self.order, x_amplitude_m=self.x_amplitude_m,
                    x_phase_deg=math.degrees(self.x_phase_rad),
                    y_amplitude_m=self.y_amplitude_m, y_phase_deg=math.degrees(self.y_phase_rad),
                    theta_amplitude_rad=self.theta_amplitude_rad,
                    theta_phase_deg=math.degrees(self.theta_phase_rad))


@dataclass(frozen=True)
class DemConfig:
    name: str
    source_path: str
    raw: dict = field(repr=False)
    # run
    steps_per_period: int
    simulated_time_s: float
    force_output_every_steps: int
    dump_interval_s: float
    restart_interval_s: float
    thermo_every_steps: int
    neighbor_skin_m: float
    # bin size of the neighbour search (None: LIGGGHTS' default, half the neighbour cutoff,
    # (76 mm + skin) / 2 = 41 mm with the 76 mm class); speed only, every bin size finds
    # the same pairs
    neighbor_bin_size_m: float | None
    seed: int
    # MPI processor grid (Px, Py, Pz), or None for LIGGGHTS' choice. LIGGGHTS 3.8 has no
    # load balancing; its own choice cuts the long deck in x, where the bed is uneven
    processors: tuple[int, int, int] | None
    # geometry
    width_m: float
    module_length_m: float
    n_modules: int
    slope_rad: float
    deck_thickness_m: float
    upper: DeckSpec
    lower: DeckSpec
    chute_y_m: float
    feed_x_m: tuple[float, float]
    band_above_upper_m: float
    # materials
    density_kg_m3: float
    wall_density_kg_m3: float
    youngs_particle_pa: float
    youngs_wall_pa: float
    poisson: float
    restitution_pp: float
    restitution_pw: float
    friction_pp: float
    friction_pw: float
    rolling_friction: float
    gravity_m_s2: float
    # contact and boundaries (optional sections; the defaults are the production set-up)
    limit_force: bool          # LIGGGHTS' limitForce: no attractive normal force at separation
    # the coefficients LIGGGHTS is given; the materials' values are the targets. With
    # limitForce the measured restitution exceeds the coefficient (vibscreen.dem.restitution)
    liggghts_restitution_pp: float
    liggghts_restitution_pw: float
    decks: tuple[str, ...]     # ("upper", "lower"), or ("upper",) for single-deck tests
    side_boundaries: str       # "walls" (the slice's side walls) or "periodic" (no walls)
    # feed
    size_classes_full: tuple[SizeClass, ...]
    min_diameter_m: float
    mass_flow_full_kg_s: float
    # motion
    frequency_hz: float
    motion_harmonics: tuple[MotionHarmonic, ...]   # about the cm, DEM frame
    cm_x_m: float
    cm_y_m: float
    motion_source: str
    motion_frame: str  # "deck" (meshes at rest, inertial forces) or "moving_mesh"
    # scale
    dem_scale: float
    # start: a checkpoint folder (vibscreen.dem.checkpoint) the run starts from, or None for
    # empty decks
    start_checkpoint: str | None = None
    # how the decks' top surfaces are cut into triangles (geometry.DECK_TOPS; the same
    # slots and surface in each): "grid", the shipped tables' conforming grid per module
    deck_top: str = "grid"
    # the screen the run is for ([screen]: the empty screen's FMU parameters and the deck
    # geometry of vibscreen.parameters.DeckGeometry), or None for the reference screen
    screen: dict | None = None
    # a transient ([motion.history]: vibscreen.dem.motion_history), after the harmonic
    # motion up to its first sample; and the time the feed stops ([feed] stop_s: a trip)
    motion_history: MotionHistory | None = None
    feed_stop_s: float | None = None
    # the speed the feed leaves the chute's insertion face with, straight down ([feed]
    # inlet_speed_m_s; the shipped runs' 1 m/s)
    feed_inlet_speed_m_s: float = 1.0

    # ---- derived ----
    @property
    def period_s(self) -> float:
        return 1.0 / self.frequency_hz

    @property
    def dt_s(self) -> float:
        # A whole number of steps per excitation period, so periods cut cleanly.
        return self.period_s / self.steps_per_period

    @property
    def total_steps(self) -> int:
        # whole output intervals, so the last force sample closes exactly at the end
        n = self.force_output_every_steps
        return int(math.ceil(round(self.simulated_time_s / self.dt_s, 6) / n)) * n

    @property
    def size_classes(self) -> tuple[SizeClass, ...]:
        return tuple(c for c in self.size_classes_full
                     if c.diameter_m >= self.min_diameter_m and c.mass_fraction > 0)

    @property
    def kept_mass_fraction(self) -> float:
        return sum(c.mass_fraction for c in self.size_classes)

    @property
    def mass_flow_kg_s(self) -> float:
        # Dropped classes are removed from the feed, not redistributed: the classes kept
        # arrive at the rate they have in the paper's feed.
        return self.mass_flow_full_kg_s * self.kept_mass_fraction

    def particle_mass_kg(self, diameter_m: float) -> float:
        return self.density_kg_m3 * math.pi / 6.0 * diameter_m ** 3

    def class_particle_rate_per_s(self, c: SizeClass) -> float:
        """Particles of one kept size class fed per second (the slice)."""
        return self.mass_flow_full_kg_s * c.mass_fraction / self.particle_mass_kg(c.diameter_m)

    @property
    def particle_rate_per_s(self) -> float:
        return sum(self.class_particle_rate_per_s(c) for c in self.size_classes)

    def rayleigh_time_s(self, diameter_m: float) -> float:
        shear = self.youngs_particle_pa / (2.0 * (1.0 + self.poisson))
        return (math.pi * 0.5 * diameter_m * math.sqrt(self.density_kg_m3 / shear)
                / (0.1631 * self.poisson + 0.8766))


def _get_bool(table: dict, key: str, where: str, default: bool) -> bool:
    value = table.get(key, default)
    if not isinstance(value, bool):
        raise ConfigError(f"[{where}] {key} = {value!r}; expected true or false")
    return value


def _choice(table: dict, key: str, where: str, allowed: tuple[str, ...], default: str) -> str:
    value = table.get(key, default)
    if value not in allowed:
        raise ConfigError(f"[{where}] {key} = {value!r}; expected one of "
                          + ", ".join(repr(a) for a in allowed))
    return value


def _decks(geo: dict) -> tuple[str, ...]:
    # single-deck runs isolate the upper deck's transport from the lower deck's load
    value = geo.get("decks", ["upper", "lower"])
    if value not in (["upper", "lower"], ["upper"]):
        raise ConfigError(f"[geometry] decks = {value!r}; expected [\"upper\", \"lower\"] "
                          "(both decks) or [\"upper\"] (the upper deck alone)")
    return tuple(value)


def _motion_harmonics(mot: dict) -> tuple[MotionHarmonic, ...]:
    """Table 2's form (peak-to-peak values and phases at the running speed) or a Fourier
    series of the running speed ([[motion.harmonic]]: order, amplitudes and phases)."""
    form = _choice(mot, "form", "motion", ("table2", "fourier"), "table2")
    if form == "table2":
        if "harmonic" in mot:
            raise ConfigError("[motion] has [[motion.harmonic]] entries but form = 'table2'; "
                              "set form = 'fourier' to use them")
        pp = [_get(mot, k, "motion", positive=True, allow_zero=True)
              for k in ("x_peak_to_peak_mm", "y_peak_to_peak_mm", "theta_peak_to_peak_rad")]
        ph = [math.radians(_get(mot, k, "motion"))
              for k in ("phase_x_deg", "phase_y_deg", "phase_theta_deg")]
        return (MotionHarmonic(1, 0.5 * (pp[0] * 1e-3), ph[0], 0.5 * (pp[1] * 1e-3), ph[1],
                               0.5 * pp[2], ph[2]),)
    rows = mot.get("harmonic")
    if not isinstance(rows, list) or not rows:
        raise ConfigError("[motion] form = 'fourier' needs [[motion.harmonic]] entries")
    out = []
    for k, h in enumerate(rows):
        where = f"motion.harmonic {k}"
        order = _get(h, "order", where, int, positive=True)
        amp = [_get(h, key, where, positive=True, allow_zero=True)
               for key in ("x_amplitude_mm", "y_amplitude_mm", "theta_amplitude_rad")]
        ph = [math.radians(_get(h, key, where))
              for key in ("x_phase_deg", "y_phase_deg", "theta_phase_deg")]
        out.append(MotionHarmonic(order, amp[0] * 1e-3, ph[0], amp[1] * 1e-3, ph[1], amp[2],
                                  ph[2]))
    orders = [h.order for h in out]
    if orders != sorted(set(orders)):
        raise ConfigError(f"[motion] harmonic orders {orders}: expected increasing, each once")
    return tuple(out)


# The [screen] section: what the post-processing needs of the screen (equations (1a)-(1f)
# place the ore relative to the empty screen's cm and its decks) and what a table records.
SCREEN_KEYS = tuple(paper_names_of_screen(reference_empty_screen(), reference_deck_geometry()))


def _screen(raw) -> dict | None:
    if "screen" not in raw:
        return None
    table = raw["screen"]
    name = _get(table, "name", "screen", str)
    values = {k: _get(table, k, "screen") for k in SCREEN_KEYS}
    return {"name": name, **values}


def _start_checkpoint(raw: dict, path: Path) -> str | None:
    start = raw.get("start")
    if start is None:
        return None
    ck = start.get("checkpoint")
    if not isinstance(ck, str) or not ck:
        raise ConfigError(f"[start] checkpoint = {ck!r}; expected the path of a checkpoint "
                          "folder, relative to the configuration file")
    folder = (path.parent / ck).resolve()
    if not (folder / "checkpoint.json").exists():
        raise ConfigError(f"[start] checkpoint = {ck!r}: {folder} holds no checkpoint.json")
    return str(folder)


def _motion_history(mot, path: Path) -> MotionHistory | None:
    spec = mot.get("history")
    if spec is None:
        return None
    f = _get(spec, "file", "motion.history", str)
    try:
        return read_history((path.parent / f).resolve())
    except HistoryError as e:
        raise ConfigError(f"[motion.history] file = {f!r}: {e}") from None


def _processors(run: dict):
    grid = run.get("processors")
    if grid is None:
        return None
    if (not isinstance(grid, list) or len(grid) != 3
            or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in grid)):
        raise ConfigError(f"[run] processors = {grid!r}; expected [Px, Py, Pz], positive integers")
    return tuple(grid)


def _liggghts_coefficient(raw: dict, name: str) -> float:
    """[contact] liggghts_<name> if given, else the material's own value."""
    contact = raw.get("contact", {})
    if f"liggghts_{name}" in contact:
        return _get(contact, f"liggghts_{name}", "contact", positive=True)
    return _get(raw["materials"], name, "materials", positive=True)


def _size_classes(feed: dict) -> tuple[SizeClass, ...]:
    d = feed.get("diameters_mm")
    pct = feed.get("mass_percent")
    if not isinstance(d, list) or not isinstance(pct, list) or len(d) != len(pct) or not d:
        raise ConfigError("[feed] needs lists diameters_mm and mass_percent of equal, "
                          f"non-zero length; got {d!r} and {pct!r}")
    total = sum(pct)
    if abs(total - 100.0) > 1e-6:
        raise ConfigError(f"[feed] mass_percent sums to {total}; expected 100")
    classes = []
    for di, pi in zip(d, pct):
        if not (di > 0 and pi >= 0):
            raise ConfigError(f"[feed] size class {di} mm at {pi} %: expected a positive "
                              "diameter and a non-negative share")
        classes.append(SizeClass(di * 1e-3, pi / 100.0))
    return tuple(classes)


def merged(base: dict, over: dict) -> dict:
    """``over`` laid on ``base``, as a new dict (neither is changed): tables merge key by
    key, any other value replaces; a table of ``over`` with ``replaces_base = true``
    replaces the base's whole (a motion of another form, whose keys would not mix)."""
    out = {k: merged(v, {}) if isinstance(v, dict) else v for k, v in base.items()}
    for k, v in over.items():
        if isinstance(v, dict) and v.get("replaces_base") is True:
            out[k] = merged({kk: vv for kk, vv in v.items() if kk != "replaces_base"}, {})
        elif isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merged(out[k], v)
        else:
            out[k] = v
    return out


# [run] keys that say when a run ends, what it writes and how fast it goes, never the state
# it has reached at a given step: a run extended past its checkpoint (runner --extend),
# given a denser force record or another processor grid after it, still holds that bed
# (vibscreen.dem.snapshot). A new [run] key belongs here only if that holds for it too.
RUN_CONTROL_KEYS = frozenset({
    "simulated_time_s", "force_output_every_steps", "dump_interval_s", "restart_interval_s",
    "thermo_every_steps", "processors", "neighbor_skin_m", "neighbor_bin_size_m"})


def changed_keys(recorded: dict, current: dict, where: str = "") -> list[str]:
    """The dotted keys whose values differ between two configurations' tables (a key in
    one only counts as changed)."""
    out = []
    for k in sorted(set(recorded) | set(current), key=str):
        place = f"{where}.{k}" if where else str(k)
        a, b = recorded.get(k), current.get(k)
        if all(isinstance(v, dict) for v in (a, b) if v is not None):
            out += changed_keys(a or {}, b or {}, place)    # a table in one only: its keys
        elif k not in recorded or k not in current or a != b:
            out.append(place)
    return out


def read_raw(path: str | Path, _seen=()) -> dict:
    """The configuration's tables; a file with ``base = "other.toml"`` (relative to it) is
    that configuration with this file's values laid over it (a feed or a start changed)."""
    path = Path(path).resolve()
    if path in _seen:
        raise ConfigError(f"{path}: its base configurations form a loop")
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"configuration file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path} is not valid TOML: {exc}") from None
    base = raw.pop("base", None)
    if base is None:
        return raw
    if not isinstance(base, str):
        raise ConfigError(f"{path}: base = {base!r}; expected the path of a configuration")
    start = raw.get("start", {}).get("checkpoint")
    if isinstance(start, str):
        # a checkpoint path is relative to the file that names it
        raw["start"]["checkpoint"] = str((path.parent / start).resolve())
    return merged(read_raw(path.parent / base, _seen + (path,)), raw)


class _Tracked(dict):
    """A configuration table that remembers which keys were looked at, so that a key no
    reader knows (a misspelling, a key of another option) is refused instead of ignored."""

    def __init__(self, data: dict):
        super().__init__({k: _track(v) for k, v in data.items()})
        self.looked_at: set = set()

    def __getitem__(self, key):
        self.looked_at.add(key)
        return super().__getitem__(key)

    def get(self, key, default=None):
        self.looked_at.add(key)
        return super().get(key, default)

    def __contains__(self, key):
        self.looked_at.add(key)
        return super().__contains__(key)

    def unknown(self, where: str = ""):
        """(place, key) of every key never looked at, nested tables included."""
        out = []
        for k, v in dict.items(self):
            place = f"{where}.{k}" if where else k
            if k not in self.looked_at:
                out.append((where, k))
            elif isinstance(v, _Tracked):
                out += v.unknown(place)
            elif isinstance(v, list):
                out += [u for i, e in enumerate(v) if isinstance(e, _Tracked)
                        for u in e.unknown(f"{place}[{i}]")]
        return out


def _track(value):
    if isinstance(value, dict):
        return _Tracked(value)
    if isinstance(value, list):
        return [_track(v) for v in value]
    return value


def load_config(path: str | Path) -> DemConfig:
    path = Path(path)
    plain = read_raw(path)
    raw = _Tracked(plain)
    for section in ("run", "geometry", "materials", "feed", "motion", "scale"):
        if section not in raw:
            raise ConfigError(f"{path}: section [{section}] is missing")
    run, geo, mat, feed, mot = (raw[s] for s in ("run", "geometry", "materials", "feed",
                                                  "motion"))
    slope = math.radians(_get(geo, "slope_deg", "geometry", positive=True))
    width = _get(geo, "width_m", "geometry", positive=True)
    module = _get(geo, "module_length_m", "geometry", positive=True)
    n_modules = _get(geo, "n_modules", "geometry", int, positive=True)
    thickness = _get(geo, "deck_thickness_m", "geometry", positive=True)

    def deck(name: str) -> DeckSpec:
        if name not in geo:
            raise ConfigError(f"[geometry.{name}] is missing")
        t = geo[name]
        where = f"geometry.{name}"
        pattern: SlotPattern = slot_pattern(
            _get(t, "slot_length_mm", where, positive=True) * 1e-3,
            _get(t, "slot_width_mm", where, positive=True) * 1e-3,
            _get(t, "open_area_percent", where, positive=True) / 100.0, module, width)
        return DeckSpec(name, _get(t, "y_feed_m", where), slope, thickness, n_modules,
                        pattern)

    upper, lower = deck("upper"), deck("lower")
    chute_y = _get(geo, "chute_y_m", "geometry")
    if not lower.y_feed_m < upper.y_feed_m < chute_y:
        raise ConfigError(f"heights lower {lower.y_feed_m} m, upper {upper.y_feed_m} m, chute "
                          f"{chute_y} m: expected lower < upper < chute")
    feed_x = geo.get("feed_x_m")
    if (not isinstance(feed_x, list) or len(feed_x) != 2
            or not 0.0 <= feed_x[0] < feed_x[1] <= upper.discharge_x_m):
        raise ConfigError(f"[geometry] feed_x_m = {feed_x!r}; expected [start, end] in metres "
                          f"within the deck (0 .. {upper.discharge_x_m:.3f})")
    classes = _size_classes(feed)
    min_d = _get(feed, "min_diameter_mm", "feed", positive=True, allow_zero=True) * 1e-3
    if not any(c.diameter_m >= min_d for c in classes):
        raise ConfigError(f"[feed] min_diameter_mm = {min_d * 1e3} drops every size class")
    cfg = DemConfig(
        name=_get(run, "name", "run", str), source_path=str(path.resolve()), raw=plain,
        steps_per_period=_get(run, "steps_per_period", "run", int, positive=True),
        simulated_time_s=_get(run, "simulated_time_s", "run", positive=True),
        force_output_every_steps=_get(run, "force_output_every_steps", "run", int,
                                      positive=True),
        dump_interval_s=_get(run, "dump_interval_s", "run", positive=True),
        restart_interval_s=_get(run, "restart_interval_s", "run", positive=True),
        thermo_every_steps=_get(run, "thermo_every_steps", "run", int, positive=True),
        neighbor_skin_m=_get(run, "neighbor_skin_m", "run", positive=True),
        neighbor_bin_size_m=(_get(run, "neighbor_bin_size_m", "run", positive=True)
                             if "neighbor_bin_size_m" in run else None),
        processors=_processors(run),
        seed=_get(run, "seed", "run", int, positive=True),
        width_m=width, module_length_m=module, n_modules=n_modules, slope_rad=slope,
        deck_thickness_m=thickness, upper=upper, lower=lower, chute_y_m=chute_y,
        feed_x_m=(float(feed_x[0]), float(feed_x[1])),
        band_above_upper_m=_get(geo, "band_above_upper_m", "geometry", positive=True),
        density_kg_m3=_get(mat, "density_kg_m3", "materials", positive=True),
        wall_density_kg_m3=_get(mat, "wall_density_kg_m3", "materials", positive=True),
        youngs_particle_pa=_get(mat, "youngs_particle_pa", "materials", positive=True),
        youngs_wall_pa=_get(mat, "youngs_wall_pa", "materials", positive=True),
        poisson=_get(mat, "poisson", "materials", positive=True),
        restitution_pp=_get(mat, "restitution_pp", "materials", positive=True),
        restitution_pw=_get(mat, "restitution_pw", "materials", positive=True),
        friction_pp=_get(mat, "friction_pp", "materials", positive=True),
        friction_pw=_get(mat, "friction_pw", "materials", positive=True),
        rolling_friction=_get(mat, "rolling_friction", "materials", positive=True,
                              allow_zero=True),
        gravity_m_s2=_get(mat, "gravity_m_s2", "materials", positive=True),
        limit_force=_get_bool(raw.get("contact", {}), "limit_force", "contact", False),
        liggghts_restitution_pp=_liggghts_coefficient(raw, "restitution_pp"),
        liggghts_restitution_pw=_liggghts_coefficient(raw, "restitution_pw"),
        decks=_decks(geo),
        side_boundaries=_choice(geo, "side_boundaries", "geometry", ("walls", "periodic"),
                                "walls"),
        size_classes_full=classes, min_diameter_m=min_d,
        mass_flow_full_kg_s=_get(feed, "mass_flow_t_per_h", "feed", positive=True) / 3.6,
        frequency_hz=_get(mot, "frequency_hz", "motion", positive=True),
        motion_harmonics=_motion_harmonics(mot),
        cm_x_m=_get(mot, "cm_x_m", "motion"), cm_y_m=_get(mot, "cm_y_m", "motion"),
        motion_source=_get(mot, "source", "motion", str),
        motion_frame=_get(mot, "frame", "motion", str),
        dem_scale=_get(raw["scale"], "dem_scale", "scale", positive=True),
        start_checkpoint=_start_checkpoint(raw, path),
        deck_top=_choice(geo, "deck_top", "geometry", DECK_TOPS, "grid"),
        screen=_screen(raw),
        motion_history=_motion_history(mot, path),
        feed_stop_s=(_get(feed, "stop_s", "feed", positive=True, allow_zero=True)
                     if "stop_s" in feed else None),
        feed_inlet_speed_m_s=(_get(feed, "inlet_speed_m_s", "feed", positive=True)
                              if "inlet_speed_m_s" in feed else 1.0),
    )
    unknown = raw.unknown()
    if unknown:
        raise ConfigError(f"{path}: unknown keys " + ", ".join(
            f"[{w}] {k}" if w else k for w, k in unknown)
            + ": no option reads them (misspelt, or meant for another section?)")
    if cfg.neighbor_bin_size_m is not None and not 0.001 <= cfg.neighbor_bin_size_m <= 1.0:
        raise ConfigError(f"[run] neighbor_bin_size_m = {cfg.neighbor_bin_size_m!r}; expected "
                          "a bin size in metres between 0.001 and 1 (the spheres are 19-76 mm)")
    if cfg.motion_frame not in ("deck", "moving_mesh"):
        raise ConfigError(f"[motion] frame = {cfg.motion_frame!r}; expected 'deck' or "
                          "'moving_mesh'")
    hist = cfg.motion_history
    if hist is not None:
        if cfg.motion_frame != "deck":
            raise ConfigError(f"[motion.history] needs frame = 'deck' (the history gives the "
                              f"frame's accelerations); frame = {cfg.motion_frame!r}")
        try:
            hist.steps(cfg.dt_s)
        except HistoryError as e:
            raise ConfigError(f"[motion.history]: {e}") from None
        if hist.end_s < cfg.total_steps * cfg.dt_s * (1.0 - 1e-12):
            raise ConfigError(f"[motion.history] {hist.path} ends at {hist.end_s!r} s; the run "
                              f"ends at {cfg.total_steps * cfg.dt_s!r} s: expected a history "
                              "that covers it")
    if not 0 < cfg.poisson < 0.5:
        raise ConfigError(f"[materials] poisson = {cfg.poisson}; expected 0 < nu < 0.5")
    for name in ("restitution_pp", "restitution_pw"):
        if not 0 < getattr(cfg, name) <= 1:
            raise ConfigError(f"[materials] {name} = {getattr(cfg, name)}; expected (0, 1]")
        if not 0.05 < getattr(cfg, "liggghts_" + name) <= 1:
            raise ConfigError(f"[contact] liggghts_{name} = {getattr(cfg, 'liggghts_' + name)}; "
                              "expected (0.05, 1] (LIGGGHTS refuses coefficients <= 0.05)")
    return cfg
