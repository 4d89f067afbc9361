"""A deck motion given as a history in time, for DEM runs of transients (a coast-down, a
run-up, a change of speed): what the deck frame needs at sampled run times, DEM frame.

The deck frame (input_deck.deck_frame_commands) needs the screen's rotation theta, the
cm's acceleration (a_x, a_y) and the angular acceleration alpha. A history gives them at
times on the run's step grid; between two samples each is linear in time, and the run
goes from sample to sample (one LIGGGHTS ``run`` per interval, the variables redefined
for it). Before the first sample the configuration's harmonic motion applies, so that a
run from a steady checkpoint continues its motion until the transient begins.

The file (CSV; ``#`` lines are comments that record how it was made):

    t_s,theta_rad,a_x_m_s2,a_y_m_s2,alpha_rad_s2,exciter_speed_hz

``exciter_speed_hz`` is the drive's speed at each sample (for the analysis: the
throw number and the exciter's phase come from the model that made the history).
"""
from __future__ import annotations

import csv
import hashlib
import io
import math
from dataclasses import dataclass
from pathlib import Path

from ..files import write_text_atomically

__all__ = ["HISTORY_COLUMNS", "MotionHistory", "read_history", "write_history"]

HISTORY_COLUMNS = ("t_s", "theta_rad", "a_x_m_s2", "a_y_m_s2", "alpha_rad_s2",
                   "exciter_speed_hz")


class HistoryError(ValueError):
    """A history file that cannot drive a run; the message names the file and the row."""


@dataclass(frozen=True)
class MotionHistory:
    path: str
    sha256: str
    t_s: tuple
    theta_rad: tuple
    a_x_m_s2: tuple
    a_y_m_s2: tuple
    alpha_rad_s2: tuple
    exciter_speed_hz: tuple

    @property
    def start_s(self) -> float:
        return self.t_s[0]

    @property
    def end_s(self) -> float:
        return self.t_s[-1]

    def steps(self, dt_s: float) -> list[int]:
        """The samples' step numbers on a run's step grid (each within 1e-6 step of it)."""
        out = []
        for k, t in enumerate(self.t_s):
            n = round(t / dt_s)
            if abs(t / dt_s - n) > 1e-6:
                raise HistoryError(f"{self.path}: sample {k} at t = {t!r} s is not on the run's "
                                   f"step grid (dt {dt_s!r} s: {t / dt_s:.9f} steps)")
            out.append(int(n))
        return out


def read_history(path: str | Path) -> MotionHistory:
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise HistoryError(f"motion history {path}: {e.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise HistoryError(f"motion history {path}: not UTF-8 text") from None
    rows = [r for r in csv.reader(line for line in text.splitlines()
                                  if line.strip() and not line.startswith("#"))]
    if not rows or tuple(rows[0]) != HISTORY_COLUMNS:
        raise HistoryError(f"motion history {path}: header {rows[0] if rows else None!r}; "
                           f"expected {','.join(HISTORY_COLUMNS)}")
    cols = [[] for _ in HISTORY_COLUMNS]
    for k, row in enumerate(rows[1:]):
        if len(row) != len(HISTORY_COLUMNS):
            raise HistoryError(f"motion history {path}: row {k} has {len(row)} fields; "
                               f"expected {len(HISTORY_COLUMNS)}")
        for j, v in enumerate(row):
            try:
                x = float(v)
            except ValueError:
                x = math.nan
            if not math.isfinite(x):
                raise HistoryError(f"motion history {path}: row {k} {HISTORY_COLUMNS[j]} = "
                                   f"{v!r}; expected a finite number")
            cols[j].append(x)
    t = cols[0]
    if len(t) < 2:
        raise HistoryError(f"motion history {path}: {len(t)} samples; expected at least 2")
    for k in range(1, len(t)):
        if not t[k] > t[k - 1]:
            raise HistoryError(f"motion history {path}: t_s {t[k]!r} at row {k} after "
                               f"{t[k - 1]!r}; expected increasing times")
    if t[0] < 0.0:
        raise HistoryError(f"motion history {path}: starts at t = {t[0]!r} s; expected >= 0")
    return MotionHistory(str(path.resolve()), hashlib.sha256(data).hexdigest(),
                         *(tuple(c) for c in cols))


def write_history(path: str | Path, columns: dict, comments: list[str]) -> Path:
    """Write a history (columns by HISTORY_COLUMNS name, equal lengths) with its comments,
    whole or not at all (vibscreen.files)."""
    path = Path(path)
    n = {len(columns[c]) for c in HISTORY_COLUMNS}
    if len(n) != 1:
        raise HistoryError(f"motion history {path}: columns of lengths {sorted(n)}")
    out = io.StringIO()
    for c in comments:
        out.write(f"# {c}\n")
    w = csv.writer(out)          # rows end in \r\n, as the committed histories were written
    w.writerow(HISTORY_COLUMNS)
    for row in zip(*(columns[c] for c in HISTORY_COLUMNS)):
        # the times in full (they must fall on a run's step grid), the motion to 12 digits
        # (far below the linear interpolation's 1e-4 between samples)
        w.writerow([repr(float(row[0]))] + [f"{float(v):.12g}" for v in row[1:]])
    return write_text_atomically(path, out.getvalue())

