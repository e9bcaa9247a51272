"""A rehearsal's figures as typed data: :class:`Metrics`, what ``metrics.json`` holds.

The loop (:func:`gravcomp.mpc.rehearsal.run`) makes them from its log; the reports, the comparison
and the command read these fields, never keys of a dict. :meth:`Metrics.to_dict` is the JSON
(schema in :mod:`gravcomp.mpc.outputs`), :meth:`Metrics.from_dict` reads it back. Lengths are in
mm where the field's name says so, times in s or ms likewise.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from gravcomp.pipeline.plan import MarginEfficiency

TRACKING_TRADE_MM = 1.0
"""A max tracking error above this means tracking was traded for something else [mm]."""


def _check(ok: bool, what: str) -> None:
    if not ok:
        raise ValueError(f"metrics: {what}")


@dataclass(frozen=True)
class Spread:
    """Max of |value| and standard deviation of a series [mm]."""

    max: float
    std: float

    def __post_init__(self) -> None:
        _check(self.max >= 0 and self.std >= 0, f"max and std ≥ 0, got {self.max}, {self.std}")


@dataclass(frozen=True)
class Peak:
    """Max of |value| and root mean square of a series (in the unit its key names)."""

    max: float
    rms: float

    def __post_init__(self) -> None:
        _check(self.max >= 0 and self.rms >= 0, f"max and rms ≥ 0, got {self.max}, {self.rms}")

    @classmethod
    def of(cls, values: np.ndarray) -> Peak:
        """The peak of a series (0, 0 when empty)."""
        v = np.abs(np.asarray(values, dtype=float))
        return cls(float(v.max()), float(np.sqrt(np.mean(v * v)))) if v.size else cls(0.0, 0.0)


@dataclass(frozen=True)
class SolverUse:
    """How the steps went: share on the fast path [-] and counts of steps."""

    fast_path_share: float
    qp_solves: int
    failures: int
    fallbacks: int
    safety_corrections: int
    unsafe_commands: int
    relaxed_margin_steps: int
    margins_dropped_steps: int
    correction_yielded_steps: int
    guard_braked_steps: int = 0
    """Steps the stop guard braked instead of sending the controller's command (:mod:`gravcomp.mpc.guard`;
    not ``braking_steps``, the rows after a protective stop)."""


@dataclass(frozen=True)
class StepTimes:
    """The controller step's time, as the loop measured it [ms]."""

    p50: float
    p99: float
    max: float


@dataclass(frozen=True)
class FaultFigures:
    """What one injected fault did (:func:`gravcomp.mpc.faults.fault_figures`): worst margin and
    negative samples over the whole run, the worst margin and tracking error during its window,
    the error after it, the recovery time [s] (None: not within the run), and the steps that fell
    back, ran on the estimate, were corrected or were unsafe during the window."""

    name: str
    start_s: float
    end_s: float
    axis: str
    what_happened: str
    worst_margin_mm: float
    negative_margin: bool
    negative_margin_samples: int
    worst_margin_during_mm: float | None
    tracking_error_during_mm: float
    tracking_error_after_mm: float
    recovery_time_s: float | None
    fallbacks: int
    estimated: int
    safety_corrections: int
    unsafe: int
    disturbance_torque_during_Nm: float | None = None
    """The largest joint torque the tilted cables put on the arm during the window [N·m] (None
    without tensions)."""


@dataclass(frozen=True)
class SupervisorFigures:
    """The supervisor's floor [mm], its prior lag, the lag it learnt (None: none) and the largest
    it used [s]."""

    floor_mm: float
    delay_max_s: float
    lag_learnt_s: float | None
    lag_used_max_s: float


@dataclass(frozen=True)
class ProtectiveStop:
    """Why and when the supervisor stopped the rig, the margins through the braking, the state at
    rest and the last state whose true margins were all ≥ the floor (None: none was)."""

    t_s: float
    reason: str
    margin: str | None
    predicted_margin_mm: float | None
    lag_s: float
    min_margin_through_braking_mm: float
    at_rest_t_s: float
    rest_state_m: dict[str, float]
    last_safe_t_s: float | None
    last_safe_margins_mm: dict[str, float] | None
    last_safe_state_m: dict[str, float] | None


@dataclass(frozen=True)
class CheckSummary:
    """The pre-campaign check: feasible or not, and the worst achievable margin [m]."""

    feasible: bool
    min_margin_m: float


@dataclass(frozen=True)
class Metrics:
    """One controller's rehearsal in figures (``metrics.json``).

    Attributes:
        steps: rows under the controller. braking_steps: rows after a protective stop, to rest.
        wall_time_s: the closed loop's wall time. preset, qp_solver: the controller's.
        tracking_error_mm: ``xc{u}``, ``zc{u}`` → the units' true global x and z minus the
            reference (the paper's Table 4 layout).
        states_mm: ``s7 … s11`` (n units: ``s{2n+1} … s{5n−4}``) → the winch offsets and the balance
            states.
        min_margin_mm: ``a1, a2, b1, b2`` → least margin along the true positions, braking
            included. negative_margin_samples: rows with any margin < 0.
        solver, step_time_ms, margin_efficiency: see their types.
        balance_bound_mm: the least max(|s10|, |s11|) any schedule within the winch limits can
            hold (None without a plan).
        faults, supervisor, protective_stop (None: no stop): see their types.
        feasibility: the check's verdict on the campaign (None until the run is completed with it).
        disturbance_torque_Nm: URDF joint name → the torque about its axis the tilted cables of the
            tracking error put on it (:mod:`gravcomp.mpc.disturbance`); tilt_force_N: ``sp{u}`` →
            the horizontal force at each interface (its magnitude); both None without tensions.
    """

    steps: int
    braking_steps: int
    wall_time_s: float
    preset: str
    qp_solver: str
    tracking_error_mm: dict[str, Spread]
    states_mm: dict[str, Spread]
    min_margin_mm: dict[str, float]
    negative_margin_samples: int
    solver: SolverUse
    step_time_ms: StepTimes
    margin_efficiency: MarginEfficiency
    balance_bound_mm: float | None
    faults: tuple[FaultFigures, ...]
    supervisor: SupervisorFigures
    protective_stop: ProtectiveStop | None
    feasibility: CheckSummary | None = None
    disturbance_torque_Nm: dict[str, Peak] | None = None
    tilt_force_N: dict[str, Peak] | None = None

    def __post_init__(self) -> None:
        _check(self.steps >= 0 and self.braking_steps >= 0, "steps and braking_steps ≥ 0")
        _check(self.negative_margin_samples >= 0, "negative_margin_samples ≥ 0")

    @property
    def balance_mm(self) -> dict[str, Spread]:
        """The balance states (``s10``, ``s11`` for three units; the same as in :attr:`states_mm`):
        of the 3n − 4 states there, after the n winch offsets."""
        names = list(self.states_mm)
        n = (len(names) + 4) // 3
        return {s: self.states_mm[s] for s in names[n:]}

    @property
    def traded(self) -> list[str]:
        """The trajectories whose max tracking error exceeds :data:`TRACKING_TRADE_MM`."""
        return [k for k, v in self.tracking_error_mm.items() if v.max > TRACKING_TRADE_MM]

    @property
    def tracking_traded(self) -> bool:
        """Some unit's max tracking error exceeds :data:`TRACKING_TRADE_MM`."""
        return bool(self.traded)

    @property
    def worst_margin_mm(self) -> float:
        """The least of the four margins over the run [mm]."""
        return min(self.min_margin_mm.values())

    def to_dict(self) -> dict[str, Any]:
        """The ``metrics.json`` content."""
        def plain(value: object) -> Any:
            if dataclasses.is_dataclass(value) and not isinstance(value, type):
                return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
            if isinstance(value, dict):
                return {k: plain(v) for k, v in value.items()}
            if isinstance(value, tuple | list):
                return [plain(v) for v in value]
            return value

        out = {f.name: plain(getattr(self, f.name)) for f in dataclasses.fields(self)}
        ordered: dict[str, Any] = {}
        for name in ("steps", "braking_steps", "wall_time_s", "preset", "qp_solver", "tracking_error_mm",
                     "states_mm"):
            ordered[name] = out[name]
        ordered["balance_mm"] = plain(self.balance_mm)
        for name in ("min_margin_mm", "negative_margin_samples", "solver", "step_time_ms", "margin_efficiency",
                     "balance_bound_mm", "faults", "supervisor", "protective_stop", "feasibility",
                     "disturbance_torque_Nm", "tilt_force_N"):
            ordered[name] = out[name]
        ordered["tracking_traded"] = self.tracking_traded
        return ordered

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Metrics:
        """Read ``metrics.json`` content back (as :meth:`to_dict` wrote it)."""
        from gravcomp.pipeline.plan import MarginEfficiency

        def spreads(d: dict[str, Any]) -> dict[str, Spread]:
            return {k: Spread(**v) for k, v in d.items()}

        def peaks(d: dict[str, Any] | None) -> dict[str, Peak] | None:
            return None if d is None else {k: Peak(**v) for k, v in d.items()}

        stop = data["protective_stop"]
        check = data.get("feasibility")
        return cls(steps=data["steps"], braking_steps=data["braking_steps"], wall_time_s=data["wall_time_s"],
                   preset=data["preset"], qp_solver=data["qp_solver"],
                   tracking_error_mm=spreads(data["tracking_error_mm"]), states_mm=spreads(data["states_mm"]),
                   min_margin_mm=dict(data["min_margin_mm"]), negative_margin_samples=data["negative_margin_samples"],
                   solver=SolverUse(**data["solver"]), step_time_ms=StepTimes(**data["step_time_ms"]),
                   margin_efficiency=MarginEfficiency(**data["margin_efficiency"]),
                   balance_bound_mm=data["balance_bound_mm"],
                   faults=tuple(FaultFigures(**f) for f in data["faults"]),
                   supervisor=SupervisorFigures(**data["supervisor"]),
                   protective_stop=None if stop is None else ProtectiveStop(**stop),
                   feasibility=None if check is None else CheckSummary(**check),
                   disturbance_torque_Nm=peaks(data.get("disturbance_torque_Nm")),
                   tilt_force_N=peaks(data.get("tilt_force_N")))
