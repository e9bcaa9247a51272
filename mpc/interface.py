"""What passes between a controller, the loop and the rig: measurements, commands, the step's
account, and the 3n axes of n units with their limits.

Axis order (the inputs of the model): unit by unit, beam x, winch offset, slider z; for the
paper's units 1, 3, 5 ``[xa1, xb1, za1, xa3, xb3, za3, xa5, xb5, za5]``
(:attr:`gravcomp.pipeline.axes.UnitLayout.axis_names`).

The seams (the do-mpc pattern; the loop, :func:`gravcomp.mpc.rehearsal.run`, owns the data):

- a :class:`Controller` has ``reset(positions_m)`` and ``step(measurement) -> command``, nothing
  else; the command is a :class:`Command` (positions and the step's :class:`StepInfo`) or bare
  positions (3n,) [m]. The loop times every step, logs it and counts its paths.
- a :class:`PlantProtocol` is what the loop and the supervisor drive: ``step(command) ->
  measurement``, ``measure()``, ``interlock()`` (the supervisor's own channel),
  ``true_positions``, ``brake()`` and ``at_rest``. :class:`gravcomp.mpc.plant.Plant` is the
  simulated rig; faults wrap a plant (:class:`gravcomp.mpc.faults.FaultyPlant`).
- optional hooks a controller may have: ``describe() -> ControllerDescription`` (what the
  metrics call its preset and QP solver), ``start_offsets()`` (the winch offsets the rig starts
  on) and ``set_solver_fault(active)`` (the ``solver-fail`` fault: ``active(t_s)`` says whether
  the optimisation is to report failure; None clears it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Measurement:
    """What the rig reports at one sample.

    Attributes:
        k: the reference sample the arm is at (a controller reads its reference at ``k``, never
            from ``t_s``): the loop's index when the arm follows its plan, else the rig's estimate
            of the arm's progress from its measured interfaces (:mod:`gravcomp.mpc.arm`).
        t_s: sample time [s].
        positions_m: (3n,) measured axis positions in input order (``[xa1, xb1, za1, xa3, …, za5]``
            for three units) [m], beams and sliders in frame A, winches along their sliders.
        valid: (3n,) which axes reported this sample (None: all).
        deviation_m: (n, 2) where the arm's interfaces are (x, z in frame A) less the reference
            at ``k`` [m], as the rig measures them: a controller tracks its reference plus this
            (None: the arm is where the reference says).
        progress: the arm's progress along the reference [samples], of which ``k`` is the nearest
            whole sample (None: ``k``); a controller may read its reference between samples.
    """

    k: int
    t_s: float
    positions_m: np.ndarray
    valid: np.ndarray | None = None
    deviation_m: np.ndarray | None = None
    progress: float | None = None


@dataclass
class StepInfo:
    """How one controller step went, as the controller tells it (the loop logs it, with the step's
    time it measures itself).

    ``path``: fast, qp or fallback (the baselines: their name; a controller without a
    :class:`StepInfo`: ``custom``); ``status``: solver status (``unconstrained`` on the fast
    path); ``violation``: largest excess of a QP row at the solution [m]; ``iterations``;
    ``solve_ms``: QP time [ms]; ``corrected``: the safety layer changed the command; ``unsafe``:
    not even the corrected command keeps every margin ≥ 0 (the supervisor stops the rig);
    ``relaxed``: a margin bound was below the clearance; ``margins_dropped``: no plan kept the
    margins, the QP ran with its margin rows softened (held as closely as the limits allow);
    ``correction_yielded``: not even then, the tracking correction yielded to the drives' limits
    by the least departure from its profile; ``estimated``: some axes did not report, the
    controller used its estimate for them; ``guard_braked``: the command would have left the
    supervisor no safe stop, the axes of its failing margins braked instead (:mod:`gravcomp.mpc.guard`).
    """

    path: str = "fast"
    status: str = "unconstrained"
    violation: float = 0.0
    iterations: int = 0
    solve_ms: float = 0.0
    corrected: bool = False
    unsafe: bool = False
    relaxed: bool = False
    margins_dropped: bool = False
    correction_yielded: bool = False
    estimated: bool = False
    guard_braked: bool = False


CONTROLLERS: tuple[str, ...] = ("mpc", "pid", "reactive", "spread")
"""The controllers gravcomp ships, by name: the state-extended MPC and the baselines."""

CUSTOM_PATH = "custom"
"""The path logged for a controller whose step returns bare positions."""


@dataclass(frozen=True)
class Command:
    """A controller's output for one period.

    Attributes:
        positions_m: (3n,) axis setpoints ``[xa1, xb1, za1, …]`` [m], in the order of
            :class:`Measurement`.
        info: how the step went (None: a controller that says nothing, logged as ``custom``).
    """

    positions_m: np.ndarray
    info: StepInfo | None = None


def as_command(output: Command | np.ndarray) -> Command:
    """A controller's output as a :class:`Command` (bare positions (3n,) are accepted)."""
    if isinstance(output, Command):
        return output
    return Command(np.asarray(output, dtype=float).reshape(-1), None)


@dataclass(frozen=True)
class ControllerDescription:
    """What the metrics report of a controller: ``preset`` and ``qp_solver`` (``none``: not an
    optimiser)."""

    preset: str
    qp_solver: str = "none"


@runtime_checkable
class Controller(Protocol):
    """All a controller must have to be rehearsed."""

    def reset(self, positions_m: np.ndarray) -> None:
        """Start again with the rig at rest at ``positions_m`` (3n,) [m] (also the last command)."""

    def step(self, measurement: Measurement) -> Command | np.ndarray:
        """The command for the period starting at ``measurement.k``."""


@runtime_checkable
class Describes(Protocol):
    """Optional: a controller that names its preset and QP solver for the metrics."""

    def describe(self) -> ControllerDescription: ...


@runtime_checkable
class ChoosesStart(Protocol):
    """Optional: a controller that says on which winch offsets the rig starts."""

    def start_offsets(self) -> np.ndarray | None:
        """(n,) the offsets at the first sample [m] (None: the rehearsal's default)."""


@runtime_checkable
class AcceptsSolverFaults(Protocol):
    """Optional: a controller whose optimisation can be made to fail (the ``solver-fail`` fault)."""

    def set_solver_fault(self, active: Callable[[float], bool] | None) -> None: ...


@runtime_checkable
class PlantProtocol(Protocol):
    """What the loop and the supervisor drive: the rig, simulated or wrapped by faults."""

    @property
    def true_positions(self) -> np.ndarray:
        """(3n,) the axes' true positions now [m] (margins are judged on these)."""

    @property
    def at_rest(self) -> bool:
        """A stop was issued and every axis has come to rest."""

    def measure(self) -> Measurement:
        """The controller's measurement of the current sample."""

    def interlock(self) -> Measurement:
        """The supervisor's own measurement of the current sample."""

    def step(self, command: np.ndarray) -> Measurement:
        """Apply ``command`` (3n,) [m] for one period; the controller's next measurement."""

    def brake(self) -> None:
        """A protective stop: every axis brakes to rest, commands are ignored from now on."""


def braking_speed(gap: np.ndarray, accel: np.ndarray | float, period: float = 1.0) -> np.ndarray:
    """The fastest an axis may close ``gap`` [m] and still brake to rest on it at ``accel``,
    sampled every ``period``: from speed v, braking at a covers about ``v²/(2a) + v T/2``, so ``v ≤
    √(a² T²/4 + 2 a |gap|) − a T/2``. In [m/s] with ``accel`` [m/s²] and ``period`` T [s]; in [m
    per period] with ``accel`` [m/period²] and ``period`` 1."""
    return np.sqrt(0.25 * (accel * period) ** 2 + 2.0 * accel * np.abs(gap)) - 0.5 * accel * period


def clip(a: np.ndarray | float, lo: np.ndarray | float, hi: np.ndarray | float) -> np.ndarray:
    """``np.clip(a, lo, hi)``'s values, by its own sums ``minimum(maximum(a, lo), hi)``, without the
    microsecond its wrapper costs on a few-element array (the control step clips a dozen times); a
    −0.0 clipped at a bound of +0.0 comes out +0.0 where np.clip keeps −0.0 (equal values)."""
    return np.minimum(np.maximum(a, lo), hi)


def rate_limited(target: np.ndarray, prev: np.ndarray, dprev: np.ndarray, d_max: np.ndarray | float,
                 dd_max: np.ndarray | float) -> np.ndarray:
    """The position nearest ``target`` an axis can reach in one period from ``prev``, having last
    moved by ``dprev``: its step changes by at most ``dd_max`` (acceleration · T²) and is at most
    ``d_max`` (speed · T) [m]."""
    step = clip(target - prev, dprev - dd_max, dprev + dd_max)
    return prev + clip(step, -d_max, d_max)
