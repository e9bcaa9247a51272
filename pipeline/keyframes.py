"""The keyframe CSV: joint and base keyframes of the arm, converted to SI by column name.

Header: ``duration_s, j1_<u>, ..., jn_<u>[, base_x_<u>, base_z_<u>, base_yaw_<u>]``. Every column
name ends in its unit; the loader converts by that suffix, so the paper's ``_deg``/``_mm`` and SI
``_rad``/``_m`` both work. ``duration`` is the time taken to reach the row from the previous one
(0 on the first row). Base columns are optional (0 when absent): base x and z along frame A's x and
z, base yaw about +y, all relative to the campaign's mount pose.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.files import check_file

LENGTH_UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3}
ANGLE_UNITS: dict[str, float] = {"rad": 1.0, "deg": math.pi / 180.0}
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3}
ALL_UNITS = {**LENGTH_UNITS, **ANGLE_UNITS, **TIME_UNITS}

BASE_COLUMNS: tuple[tuple[str, dict[str, float]], ...] = (
    ("base_x", LENGTH_UNITS), ("base_z", LENGTH_UNITS), ("base_yaw", ANGLE_UNITS))

_COLUMN = re.compile(r"^(duration|j(?P<j>[1-9][0-9]*)|base_x|base_z|base_yaw)_(?P<unit>[A-Za-z0-9]+)$")


@dataclass(frozen=True)
class Keyframes:
    """Keyframes in SI.

    Attributes:
        path: the CSV file.
        durations_s: (K,) time to reach each row from the previous one [s]; ``durations_s[0] == 0``.
        q: (K, n) joint positions [rad or m], in the URDF's convention.
        base: (K, 3) base x [m], base z [m], base yaw [rad], relative to the mount pose.
    """

    path: Path
    durations_s: np.ndarray
    q: np.ndarray
    base: np.ndarray

    @property
    def times_s(self) -> np.ndarray:
        """(K,) time of each keyframe from the start [s]."""
        return np.cumsum(self.durations_s)

    @property
    def duration_s(self) -> float:
        """Total duration [s]."""
        return float(np.sum(self.durations_s))


EXCERPT_CHARS = 40
"""Longest excerpt of a file's content an error message shows [characters]."""

KEYFRAMES_MAX_BYTES = 64 * 1024**2
"""Largest keyframe file read [bytes] (a campaign has thousands of keyframes, not millions)."""


def excerpt(text: str) -> str:
    """``text`` as an error message may show it: stripped, at most :data:`EXCERPT_CHARS`."""
    text = text.strip()
    return repr(text if len(text) <= EXCERPT_CHARS else text[:EXCERPT_CHARS] + "…")


def load_keyframes(path: str | Path, joint_kinds: list[str],
                   joint_limits: tuple[np.ndarray, np.ndarray] | None = None,
                   joint_names: list[str] | None = None, min_duration_s: float = 0.0,
                   max_total_s: float = math.inf) -> Keyframes:
    """Read a keyframe CSV.

    Args:
        path: the CSV file.
        joint_kinds: ``"revolute"`` or ``"prismatic"`` for each of the n joint columns j1..jn;
            revolute columns take angle units, prismatic ones length units.
        joint_limits: (lower, upper), each (n,) [rad or m]: every keyframe must lie within them.
        joint_names: URDF names of the joints, for error messages.
        min_duration_s: the shortest segment accepted [s] (the control period: a shorter one
            would be a jump between two samples).
        max_total_s: the longest campaign accepted [s] (the sample budget).

    Raises:
        InputError: empty file, missing/unknown/duplicate column, unknown unit suffix, a cell
            that is not a finite number, a non-positive duration after the first row, or a joint
            value beyond its limit; the message names the file, the row and the column.
    """
    source = Path(path)
    n = len(joint_kinds)
    names = joint_names or [f"j{i + 1}" for i in range(n)]
    check_file(source, "keyframe file", KEYFRAMES_MAX_BYTES)
    try:
        with open(source, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            numbered = [(reader.line_num, r) for r in reader]
    except FileNotFoundError:
        raise InputError(source, "", "keyframe file does not exist") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(source, "", f"cannot be read as CSV ({exc})") from None
    numbered = [(n, r) for n, r in numbered if any(cell.strip() for cell in r)]
    if not numbered:
        raise InputError(source, "", "empty file; expected a header and at least two keyframes")
    lines = [n for n, _ in numbered]            # each row's line as a text editor counts it
    rows = [r for _, r in numbered]
    header = [h.strip() for h in rows[0]]

    scale: dict[str, tuple[int, float]] = {}  # quantity -> (column index, factor to SI)
    for col, name in enumerate(header):
        m = _COLUMN.match(name)
        if m is None:
            raise InputError(source, f"row {lines[0]}, column {col + 1} {excerpt(name)}",
                             "a name like duration_s, j1_deg, base_x_mm or base_yaw_rad")
        quantity = name[: -len(m["unit"]) - 1]
        unit = m["unit"]
        if quantity in scale:
            raise InputError(source, f"column {col + 1} {name!r}", f"{quantity} appears twice")
        if quantity == "duration":
            allowed = TIME_UNITS
        elif m["j"] is not None:
            j = int(m["j"])
            if j > n:
                raise InputError(source, f"column {col + 1} {name!r}",
                                 f"joint columns j1..j{n} (the model has {n} joints)")
            allowed = ANGLE_UNITS if joint_kinds[j - 1] == "revolute" else LENGTH_UNITS
        else:
            allowed = dict(BASE_COLUMNS)[quantity]
        if unit not in allowed:
            what = "unknown unit suffix" if unit not in ALL_UNITS else "wrong kind of unit"
            raise InputError(source, f"column {col + 1} {name!r}",
                             f"{what} {unit!r}; expected one of {', '.join('_' + u for u in allowed)}")
        scale[quantity] = (col, allowed[unit])

    required = ["duration"] + [f"j{i + 1}" for i in range(n)]
    for quantity in required:
        if quantity not in scale:
            raise InputError(source, "header", f"missing column {quantity}_<unit>")

    body = rows[1:]
    if len(body) < 2:
        raise InputError(source, "", f"at least two keyframes expected, found {len(body)}")
    values = np.zeros((len(body), len(header)))
    for r, row in enumerate(body):
        line = lines[r + 1]
        if len(row) != len(header):
            raise InputError(source, f"row {line}", f"{len(header)} cells, found {len(row)}")
        for col, cell in enumerate(row):
            try:
                value = float(cell)
            except ValueError:
                value = math.nan
                bad = f"a number, got {excerpt(cell)}"
            else:
                bad = f"a finite number, got {excerpt(cell)}"
            if not math.isfinite(value):
                raise InputError(source, f"row {line}, column {header[col]!r}", bad)
            values[r, col] = value

    def column(quantity: str) -> np.ndarray:
        if quantity not in scale:
            return np.zeros(len(body))
        col, factor = scale[quantity]
        return values[:, col] * factor

    durations = column("duration")
    if durations[0] != 0.0:
        raise InputError(source, f"row {lines[1]}, column {header[scale['duration'][0]]!r}",
                         f"0 on the first keyframe (it is the start), got {values[0, scale['duration'][0]]}")
    for r in range(1, len(body)):
        if durations[r] <= 0.0 or durations[r] < min_duration_s:
            shortest = "a positive duration" + ("" if min_duration_s <= 0 else
                                                f" of at least the control period {min_duration_s:g} s")
            raise InputError(source, f"row {lines[r + 1]}, column {header[scale['duration'][0]]!r}",
                             f"{shortest}, got {values[r, scale['duration'][0]]}")
    if durations.sum() > max_total_s:
        raise InputError(source, f"column {header[scale['duration'][0]]!r}",
                         f"a campaign of at most {max_total_s:g} s in total (the sample budget), got "
                         f"{durations.sum():g} s")

    q = np.column_stack([column(f"j{i + 1}") for i in range(n)]) if n else np.zeros((len(body), 0))
    if joint_limits is not None:
        lower, upper = joint_limits
        for j in range(n):
            bad_rows = np.nonzero((q[:, j] < lower[j]) | (q[:, j] > upper[j]))[0]
            if bad_rows.size:
                r = int(bad_rows[0])
                heading = header[scale[f"j{j + 1}"][0]]
                factor = scale[f"j{j + 1}"][1]
                raise InputError(source, f"row {lines[r + 1]}, column {heading!r}",
                                 f"joint {names[j]} within its URDF limits "
                                 f"[{lower[j] / factor:.6g}, {upper[j] / factor:.6g}], "
                                 f"got {q[r, j] / factor:.6g}")
    base = np.column_stack([column(qn) for qn, _ in BASE_COLUMNS])
    return Keyframes(path=source, durations_s=durations, q=q, base=base)
