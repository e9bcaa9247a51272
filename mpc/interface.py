"""What passes between a controller and the rig: measurements, commands, per-step records, and
the nine axes with their limits.

Axis order (the inputs of the model): ``[xa1, xb1, za1, xa3, xb3, za3, xa5, xb5, za5]`` — beam x,
winch offset, slider z for units 1, 3, 5. Every controller has ``step(measurement) -> command``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gravcomp.pipeline.campaign import Rig

XA = (0, 3, 6)
"""Input indices of the beams (units 1, 3, 5)."""
XB = (1, 4, 7)
"""Input indices of the winch offsets."""
ZA = (2, 5, 8)
"""Input indices of the sliders."""


@dataclass(frozen=True)
class Measurement:
    """What the rig reports at one sample.

    Attributes:
        t_s: sample time [s].
        positions_m: (9,) measured axis positions ``[xa1, xb1, za1, xa3, xb3, za3, xa5, xb5, za5]``
            [m], beams and sliders in frame A, winches along their sliders.
        valid: (9,) which axes reported this sample (None: all).
    """

    t_s: float
    positions_m: np.ndarray
    valid: np.ndarray | None = None

    def filled(self, estimate: np.ndarray) -> tuple[np.ndarray, bool]:
        """(9,) positions with the axes that did not report replaced by ``estimate``; and whether
        any was (a dropout: the controller runs on its estimate and says so)."""
        positions = np.asarray(self.positions_m, dtype=float)
        if self.valid is None or bool(np.all(self.valid)):
            return positions, False
        return np.where(self.valid, positions, estimate), True


@dataclass
class StepRecord:
    """How one controller step went (the rehearsal logs it).

    ``path``: fast, qp or fallback (the baselines: ``pid`` or ``reactive``); ``status``: solver
    status (``unconstrained`` on the fast path); ``violation``: largest excess of a QP row at the
    solution [m]; ``iterations``; ``solve_ms``: QP time [ms]; ``step_ms``: whole step [ms];
    ``corrected``: the safety layer changed the command; ``unsafe``: not even the corrected
    command keeps every margin ≥ 0; ``relaxed``: a margin bound was below the clearance;
    ``margins_dropped``: no plan kept the margins, the QP ran without its margin rows;
    ``estimated``: some axes did not report, the controller used its own estimate for them.
    """

    path: str = "fast"
    status: str = "unconstrained"
    violation: float = 0.0
    iterations: int = 0
    solve_ms: float = 0.0
    step_ms: float = 0.0
    corrected: bool = False
    unsafe: bool = False
    relaxed: bool = False
    margins_dropped: bool = False
    estimated: bool = False


@dataclass(frozen=True)
class AxisArrays:
    """Per-axis limits in input order, each (9,): travel [m], speed [m/s], acceleration [m/s²]."""

    lower: np.ndarray
    upper: np.ndarray
    speed: np.ndarray
    accel: np.ndarray

    @classmethod
    def of(cls, rig: Rig) -> AxisArrays:
        arr = {k: np.zeros(9) for k in ("lower", "upper", "speed", "accel")}
        for axes, lim in ((XA, rig.beam), (XB, rig.winch), (ZA, rig.slider)):
            idx = list(axes)
            arr["lower"][idx] = lim.travel_min_m
            arr["upper"][idx] = lim.travel_max_m
            arr["speed"][idx] = lim.speed_max_m_s
            arr["accel"][idx] = lim.accel_max_m_s2
        return cls(**arr)


def rate_limited(target: np.ndarray, prev: np.ndarray, dprev: np.ndarray, d_max: np.ndarray | float,
                 dd_max: np.ndarray | float) -> np.ndarray:
    """The position nearest ``target`` an axis can reach in one period from ``prev``, having last
    moved by ``dprev``: its step changes by at most ``dd_max`` (acceleration · T²) and is at most
    ``d_max`` (speed · T) [m]."""
    step = np.clip(target - prev, dprev - dd_max, dprev + dd_max)
    return prev + np.clip(step, -d_max, d_max)


def new_counts() -> dict[str, int]:
    """The counters every controller keeps."""
    return {"fast": 0, "qp": 0, "fallback": 0, "failures": 0, "safety_corrections": 0, "unsafe": 0,
            "relaxed": 0, "margins_dropped": 0, "estimated": 0}


class CommandHistory:
    """The last commands sent: the estimate of where an axis is when it does not report is the
    command issued one delay ago (the plant's nominal response)."""

    def __init__(self, delay_steps: int, command: np.ndarray) -> None:
        self.delay_steps = delay_steps
        self.sent = [np.asarray(command, dtype=float).copy()] * max(delay_steps, 1)

    def push(self, command: np.ndarray) -> None:
        self.sent.append(np.asarray(command, dtype=float).copy())
        del self.sent[: -max(self.delay_steps, 1)]

    def estimate(self) -> np.ndarray:
        return self.sent[0]


class Controller(Protocol):
    """What the rehearsal needs of a controller."""

    preset: str
    solver_name: str
    records: list[StepRecord]
    counts: dict[str, int]

    def reset(self, command: np.ndarray) -> None: ...

    def step(self, measurement: Measurement) -> np.ndarray: ...
