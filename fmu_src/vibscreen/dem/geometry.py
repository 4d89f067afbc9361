"""Triangle meshes of the DEM slice, generated from the configuration (never drawn by hand).

DEM frame (docs/model.md, "The DEM frame"): x_dem horizontal from the feed end
toward the discharge end, y_dem up from the floor, z across the slice (0 .. width).
Each deck is a plate of the configured thickness that descends from the feed end at the
slope beta; its top surface passes through (0, y_feed) and carries rectangular slots that
are long in the flow direction, with the slot walls running through the plate.

The top surface is a conforming structured grid (every slot edge is a grid line and every
cell edge is shared by at most two triangles), because LIGGGHTS only merges contacts of
coplanar neighbours that share whole edges; T-junctions would double-count a particle that
rests across one.
"""
from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass

__all__ = ["SlotPattern", "DeckSpec", "slot_pattern", "deck_triangles", "DECK_TOPS", "wall_triangles",
           "back_wall_triangles", "rectangle_triangles", "write_ascii_stl",
           "deck_top_height_m"]

Vec = tuple[float, float, float]
Triangle = tuple[Vec, Vec, Vec]


@dataclass(frozen=True)
class SlotPattern:
    """Slots of one square module: counts along the flow and across, and the achieved
    open area (which differs slightly from the nominal one because counts are integers)."""

    slot_length_m: float
    slot_width_m: float
    rows_along_flow: int
    columns_across: int
    module_length_m: float
    module_width_m: float

    @property
    def open_area_fraction(self) -> float:
        return (self.rows_along_flow * self.columns_across * self.slot_length_m
                * self.slot_width_m) / (self.module_length_m * self.module_width_m)

    def slot_intervals_along(self) -> list[tuple[float, float]]:
        """(start, end) of each slot row along the module, centred in equal pitches."""
        pitch = self.module_length_m / self.rows_along_flow
        half = 0.5 * (pitch - self.slot_length_m)
        return [(i * pitch + half, i * pitch + half + self.slot_length_m)
                for i in range(self.rows_along_flow)]

    def slot_intervals_across(self) -> list[tuple[float, float]]:
        pitch = self.module_width_m / self.columns_across
        half = 0.5 * (pitch - self.slot_width_m)
        return [(j * pitch + half, j * pitch + half + self.slot_width_m)
                for j in range(self.columns_across)]


def slot_pattern(slot_length_m: float, slot_width_m: float, open_area_fraction: float,
                 module_length_m: float, module_width_m: float,
                 min_bar_m: float = 0.005) -> SlotPattern:
    """The integer slot arrangement whose open area is closest to the nominal one.

    Every (rows, columns) pair that leaves bars of at least ``min_bar_m`` between slots is
    considered; ties go to the squarer pitch.
    """
    for name, value in (("slot_length_m", slot_length_m), ("slot_width_m", slot_width_m),
                        ("module_length_m", module_length_m),
                        ("module_width_m", module_width_m)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} = {value!r}; expected a positive length in metres")
    if not 0.0 < open_area_fraction < 1.0:
        raise ValueError(f"open_area_fraction = {open_area_fraction!r}; expected a "
                         "fraction between 0 and 1 (e.g. 0.30 for 30 %)")
    best = None
    max_rows = int(module_length_m // (slot_length_m + min_bar_m))
    max_cols = int(module_width_m // (slot_width_m + min_bar_m))
    for rows in range(1, max_rows + 1):
        for cols in range(1, max_cols + 1):
            p = SlotPattern(slot_length_m, slot_width_m, rows, cols, module_length_m,
                            module_width_m)
            err = abs(p.open_area_fraction - open_area_fraction)
            squareness = abs(math.log((module_length_m / rows) / (module_width_m / cols)))
            key = (round(err, 6), squareness)
            if best is None or key < best[0]:
                best = (key, p)
    if best is None:
        raise ValueError(f"slots of {slot_length_m} x {slot_width_m} m do not fit in a "
                         f"{module_length_m} x {module_width_m} m module")
    return best[1]


@dataclass(frozen=True)
class DeckSpec:
    """One deck: top surface through (0, y_feed_m) in the DEM frame, descending at slope."""

    name: str
    y_feed_m: float
    slope_rad: float
    thickness_m: float
    n_modules: int
    pattern: SlotPattern

    @property
    def length_m(self) -> float:
        return self.n_modules * self.pattern.module_length_m

    @property
    def discharge_x_m(self) -> float:
        return self.length_m * math.cos(self.slope_rad)


def deck_top_height_m(y_feed_m: float, slope_rad: float, x_dem_m: float) -> float:
    """Height of a deck's top surface at horizontal position x_dem (DEM frame)."""
    return y_feed_m - x_dem_m * math.tan(slope_rad)


def _deck_point(spec: DeckSpec, s: float, n: float, z: float) -> Vec:
    # s along the deck (down-slope), n along its upward normal, z across.
    cb, sb = math.cos(spec.slope_rad), math.sin(spec.slope_rad)
    return (s * cb + n * sb, spec.y_feed_m - s * sb + n * cb, z)


def rectangle_triangles(p00: Vec, p10: Vec, p11: Vec, p01: Vec) -> list[Triangle]:
    """Two triangles of a planar quadrilateral, keeping the vertex order's orientation."""
    return [(p00, p10, p11), (p00, p11, p01)]


def _breaks(intervals: list[tuple[float, float]], length: float) -> list[float]:
    points = {0.0, length}
    for a, b in intervals:
        points.add(a)
        points.add(b)
    return sorted(points)


DECK_TOPS = ("grid", "joined_modules", "merged_bars")


def deck_triangles(spec: DeckSpec, top: str = "grid") -> list[Triangle]:
    """Top surface with slots, plus the slot walls through the plate thickness.

    ``top`` is how the top surface between the slots is cut into triangles (the slots,
    their walls and the surface itself are the same in all three):

    - "grid" (the shipped tables): each module a conforming grid of its slot edges;
    - "joined_modules": the same grid without the lines at the module joints (the half bar
      rows of neighbouring modules are one row of cells), still conforming;
    - "merged_bars": every bar row between slot rows one strip across the width (two
      triangles): fewer triangles, but the strips' long edges meet the slot rows' cells at
      T-junctions, where LIGGGHTS finds no shared edge and keeps both edges active.
    """
    if top != "grid":
        return _deck_triangles_rows(spec, top)
    pat = spec.pattern
    along = pat.slot_intervals_along()
    across = pat.slot_intervals_across()
    s_breaks_module = _breaks(along, pat.module_length_m)
    z_breaks = _breaks(across, pat.module_width_m)
    slot_s = {s_breaks_module.index(a) for a, _ in along}
    slot_z = {z_breaks.index(a) for a, _ in across}
    tris: list[Triangle] = []
    depth = -spec.thickness_m
    for m in range(spec.n_modules):
        s0 = m * pat.module_length_m
        for i in range(len(s_breaks_module) - 1):
            sa, sb = s0 + s_breaks_module[i], s0 + s_breaks_module[i + 1]
            for j in range(len(z_breaks) - 1):
                za, zb = z_breaks[j], z_breaks[j + 1]
                if i in slot_s and j in slot_z:
                    # The slot: four walls from the top surface down through the plate.
                    top = [_deck_point(spec, sa, 0.0, za), _deck_point(spec, sb, 0.0, za),
                           _deck_point(spec, sb, 0.0, zb), _deck_point(spec, sa, 0.0, zb)]
                    bot = [_deck_point(spec, sa, depth, za),
                           _deck_point(spec, sb, depth, za),
                           _deck_point(spec, sb, depth, zb),
                           _deck_point(spec, sa, depth, zb)]
                    for q in range(4):
                        r = (q + 1) % 4
                        tris += rectangle_triangles(top[q], top[r], bot[r], bot[q])
                    continue
                tris += rectangle_triangles(_deck_point(spec, sa, 0.0, za),
                                            _deck_point(spec, sa, 0.0, zb),
                                            _deck_point(spec, sb, 0.0, zb),
                                            _deck_point(spec, sb, 0.0, za))
    return tris


def _slot_walls(spec: DeckSpec, sa: float, sb: float, za: float, zb: float) -> list[Triangle]:
    depth = -spec.thickness_m
    top = [_deck_point(spec, sa, 0.0, za), _deck_point(spec, sb, 0.0, za),
           _deck_point(spec, sb, 0.0, zb), _deck_point(spec, sa, 0.0, zb)]
    bot = [_deck_point(spec, sa, depth, za), _deck_point(spec, sb, depth, za),
           _deck_point(spec, sb, depth, zb), _deck_point(spec, sa, depth, zb)]
    tris: list[Triangle] = []
    for q in range(4):
        r = (q + 1) % 4
        tris += rectangle_triangles(top[q], top[r], bot[r], bot[q])
    return tris


def _deck_triangles_rows(spec: DeckSpec, top: str) -> list[Triangle]:
    """deck_triangles for the tops other than "grid": the deck as rows along the flow,
    each a slot row (cells between the slot columns and the slots) or a bar row."""
    if top not in DECK_TOPS:
        raise ValueError(f"deck top {top!r}; expected one of {', '.join(DECK_TOPS)}")
    pat = spec.pattern
    along = pat.slot_intervals_along()
    z_breaks = _breaks(pat.slot_intervals_across(), pat.module_width_m)
    slot_z = {z_breaks.index(a) for a, _ in pat.slot_intervals_across()}
    # rows along the whole deck: (start, end, is_slot_row)
    rows: list[tuple[float, float, bool]] = []
    for m in range(spec.n_modules):
        s0 = m * pat.module_length_m
        edge = s0
        for a, b in along:
            rows.append((edge, s0 + a, False))
            rows.append((s0 + a, s0 + b, True))
            edge = s0 + b
        rows.append((edge, s0 + pat.module_length_m, False))
    if top == "joined_modules":
        joined: list[tuple[float, float, bool]] = []
        for row in rows:
            if joined and not row[2] and not joined[-1][2]:
                joined[-1] = (joined[-1][0], row[1], False)   # bar rows meeting at a joint
            else:
                joined.append(row)
        rows = joined
    tris: list[Triangle] = []
    for sa, sb, is_slot_row in rows:
        if not is_slot_row and top == "merged_bars":
            tris += rectangle_triangles(_deck_point(spec, sa, 0.0, 0.0),
                                        _deck_point(spec, sa, 0.0, pat.module_width_m),
                                        _deck_point(spec, sb, 0.0, pat.module_width_m),
                                        _deck_point(spec, sb, 0.0, 0.0))
            continue
        for j in range(len(z_breaks) - 1):
            za, zb = z_breaks[j], z_breaks[j + 1]
            if is_slot_row and j in slot_z:
                tris += _slot_walls(spec, sa, sb, za, zb)
                continue
            tris += rectangle_triangles(_deck_point(spec, sa, 0.0, za),
                                        _deck_point(spec, sa, 0.0, zb),
                                        _deck_point(spec, sb, 0.0, zb),
                                        _deck_point(spec, sb, 0.0, za))
    return tris


def wall_triangles(x0_m: float, x1_m: float, y0_m: float, y1_m: float, z_m: float,
                   panel_m: float) -> list[Triangle]:
    """A side wall in the plane z = z_m, split into panels no larger than panel_m so that
    no triangle spans many neighbour-list bins."""
    nx = max(1, math.ceil((x1_m - x0_m) / panel_m))
    ny = max(1, math.ceil((y1_m - y0_m) / panel_m))
    xs = [x0_m + (x1_m - x0_m) * i / nx for i in range(nx + 1)]
    ys = [y0_m + (y1_m - y0_m) * j / ny for j in range(ny + 1)]
    tris: list[Triangle] = []
    for i in range(nx):
        for j in range(ny):
            tris += rectangle_triangles((xs[i], ys[j], z_m), (xs[i + 1], ys[j], z_m),
                                        (xs[i + 1], ys[j + 1], z_m),
                                        (xs[i], ys[j + 1], z_m))
    return tris


def back_wall_triangles(x_m: float, y0_m: float, y1_m: float, width_m: float,
                        panel_m: float) -> list[Triangle]:
    """The feed-end wall in the plane x = x_m."""
    ny = max(1, math.ceil((y1_m - y0_m) / panel_m))
    ys = [y0_m + (y1_m - y0_m) * j / ny for j in range(ny + 1)]
    tris: list[Triangle] = []
    for j in range(ny):
        tris += rectangle_triangles((x_m, ys[j], 0.0), (x_m, ys[j], width_m),
                                    (x_m, ys[j + 1], width_m), (x_m, ys[j + 1], 0.0))
    return tris


def _normal(t: Triangle) -> Vec:
    (ax, ay, az), (bx, by, bz), (cx, cy, cz) = t
    ux, uy, uz = bx - ax, by - ay, bz - az
    vx, vy, vz = cx - ax, cy - ay, cz - az
    nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    if norm == 0.0:
        raise ValueError(f"degenerate triangle {t}")
    return nx / norm, ny / norm, nz / norm


def write_ascii_stl(path: str, solid_name: str, triangles: list[Triangle]) -> None:
    """Write an ASCII STL atomically (temp file in the same folder, then rename)."""
    if not triangles:
        raise ValueError(f"no triangles for {solid_name!r}; refusing to write an empty STL")
    lines = [f"solid {solid_name}"]
    for t in triangles:
        nx, ny, nz = _normal(t)
        lines.append(f"  facet normal {nx:.9e} {ny:.9e} {nz:.9e}")
        lines.append("    outer loop")
        for x, y, z in t:
            lines.append(f"      vertex {x:.9e} {y:.9e} {z:.9e}")
        lines.append("    endloop")
        lines.append("  endfacet")
    lines.append(f"endsolid {solid_name}")
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp_", suffix=".stl")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write("\n".join(lines) + "\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
