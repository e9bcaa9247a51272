"""The closed-loop rehearsal of a whole campaign: the controller wired to the plant.

``measurement = plant.step(command)``, ``command = controller.step(measurement)``, every period
from the first sample to the last; the rehearsal only wires them and logs what happened.
"""

from __future__ import annotations

import dataclasses
import operator
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gravcomp.mpc.arm import LOCK_LOSS_PERIODS, ArmTracker, SimulatedArm
from gravcomp.mpc.disturbance import Disturbance, disturbance
from gravcomp.mpc.interface import (
    CONTROLLERS,
    CUSTOM_PATH,
    AcceptsSolverFaults,
    ChoosesStart,
    Controller,
    ControllerDescription,
    Describes,
    Measurement,
    PlantProtocol,
    StepInfo,
    as_command,
)
from gravcomp.mpc.metrics import (
    FaultFigures,
    Metrics,
    Peak,
    ProtectiveStop,
    SolverUse,
    Spread,
    StepTimes,
    SupervisorFigures,
)
from gravcomp.mpc.plant import Plant
from gravcomp.mpc.supervisor import StopDecision, Supervisor
from gravcomp.pipeline.axes import THREE_UNITS, UnitLayout, global_x
from gravcomp.pipeline.campaign import Campaign, Fault
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.feasibility import Check
from gravcomp.pipeline.followable import followed_reference
from gravcomp.pipeline.plan import MarginEfficiency, margin_efficiency
from gravcomp.pipeline.reference import Reference, campaign_model


@dataclass(frozen=True)
class RehearsalLog:
    """Everything a rehearsal records, one row per step; the loop fills it.

    Attributes:
        t_s: (K,) [s]. ref_x, ref_z: (K, n) the reference of the n units [m].
        command: (K, 3n) commands sent [m]. position: (K, 3n) true axis positions at t (before
            noise) [m]. states: (K, 3n−4) the offsets and balance states from the true positions,
            named by :attr:`~gravcomp.pipeline.axes.UnitLayout.offset_state_names` (``s7 … s11``
            for three units) [m].
        margins: (K, 3n−5) from the true positions, f of the reference, named by
            :attr:`~gravcomp.pipeline.axes.UnitLayout.margin_names` (``[a1, a2, b1, b2]``) [m].
        path, status: (K,) str per step, from the controller's :class:`StepInfo` (``stop`` /
            ``braking`` after a protective stop). step_ms: (K,) controller step time the loop
            measured [ms]. violation [m], iterations, solve_ms [ms]: (K,) the QP's, per step.
        corrected, unsafe, relaxed, margins_dropped, correction_yielded, estimated, guard_braked: (K,)
            bool, per step (see :class:`StepInfo`).
        controlled: the rows under the controller; after them the rig was braking to rest.
        layout: the units (their names and indices).
    """

    t_s: np.ndarray
    ref_x: np.ndarray
    ref_z: np.ndarray
    command: np.ndarray
    position: np.ndarray
    states: np.ndarray
    margins: np.ndarray
    path: np.ndarray
    status: np.ndarray
    step_ms: np.ndarray
    violation: np.ndarray
    iterations: np.ndarray
    solve_ms: np.ndarray
    corrected: np.ndarray
    unsafe: np.ndarray
    relaxed: np.ndarray
    margins_dropped: np.ndarray
    correction_yielded: np.ndarray
    estimated: np.ndarray
    guard_braked: np.ndarray
    controlled: int
    layout: UnitLayout = THREE_UNITS

    @property
    def error_x(self) -> np.ndarray:
        """(K, n) global x of the units minus the reference [m]."""
        return global_x(self.position) - self.ref_x

    @property
    def error_z(self) -> np.ndarray:
        """(K, n) slider z minus the reference [m]."""
        return self.position[:, self.layout.za] - self.ref_z

    def counts(self) -> dict[str, int]:
        """How often each path was taken over the controlled rows, and the events counted."""
        C = self.controlled
        paths, n = np.unique(self.path[:C].astype(str), return_counts=True)
        out = {"fast": 0, "qp": 0, "fallback": 0}
        out.update({str(p): int(c) for p, c in zip(paths, n, strict=True)})
        out["failures"] = out.get("fallback", 0)
        for flag, count in STEP_FLAGS:
            out[count] = int(np.count_nonzero(getattr(self, flag)[:C]))
        return out


STEP_FLAGS: tuple[tuple[str, str], ...] = (("corrected", "safety_corrections"), ("unsafe", "unsafe"),
                                           ("relaxed", "relaxed"), ("margins_dropped", "margins_dropped"),
                                           ("correction_yielded", "correction_yielded"), ("estimated", "estimated"),
                                           ("guard_braked", "guard_braked"))
"""Each :class:`StepInfo` flag (a column of the log) and the count it makes."""

_step_flags = operator.attrgetter(*(flag for flag, _ in STEP_FLAGS))
"""A :class:`StepInfo`'s flags in :data:`STEP_FLAGS`' order, as a tuple."""


class _StepBuffers:
    """The per-step columns of the log, preallocated for ``K`` rows (the hot path writes into them)."""

    def __init__(self, K: int) -> None:
        self.path = np.empty(K, dtype=object)
        self.status = np.empty(K, dtype=object)
        self.step_ms = np.zeros(K)
        self.violation = np.zeros(K)
        self.iterations = np.zeros(K, dtype=int)
        self.solve_ms = np.zeros(K)
        self.flags = np.zeros((K, len(STEP_FLAGS)), dtype=bool)   # a row per step: one write

    def put(self, k: int, info: StepInfo | None, step_ms: float) -> None:
        self.step_ms[k] = step_ms
        if info is None:
            self.path[k], self.status[k] = CUSTOM_PATH, ""
            return
        self.path[k], self.status[k] = info.path, info.status
        self.violation[k], self.iterations[k], self.solve_ms[k] = info.violation, info.iterations, info.solve_ms
        self.flags[k] = _step_flags(info)

    def columns(self, controlled: int, rows: int) -> dict[str, np.ndarray]:
        """The columns of ``rows`` rows: the ``controlled`` ones, then the braking (``stop``)."""
        C, extra = controlled, rows - controlled
        out: dict[str, np.ndarray] = {
            "path": np.concatenate([self.path[:C], np.full(extra, "stop", dtype=object)]),
            "status": np.concatenate([self.status[:C], np.full(extra, "braking", dtype=object)]),
        }
        for name in ("step_ms", "violation", "iterations", "solve_ms"):
            col = getattr(self, name)
            out[name] = np.concatenate([col[:C], np.zeros(extra, dtype=col.dtype)])
        for i, (flag, _) in enumerate(STEP_FLAGS):
            out[flag] = np.concatenate([self.flags[:C, i], np.zeros(extra, dtype=bool)])
        return out


@dataclass(frozen=True)
class ControllerRun:
    """One controller's finished rehearsal: its log and metrics, the counts of its steps, and the
    exception the controller raised, if it did."""

    name: str
    preset: str
    log: RehearsalLog
    metrics: Metrics
    counts: dict[str, int] = field(default_factory=dict)
    error: Exception | None = None
    """What the controller raised, when its run ended in a protective stop for it (its traceback
    kept in ``error.__traceback__``)."""
    disturbance: Disturbance | None = None
    """The tilted cables' forces and torques on the arm, per row (:mod:`gravcomp.mpc.disturbance`;
    None when the reference has no tensions)."""


def rig_reference(reference: Reference, feasibility: Check) -> Reference:
    """The reference the rig follows: as the check found the rig can follow it, at its limits where
    the reference's own motion breaks them (:mod:`gravcomp.pipeline.followable`); the reference
    itself elsewhere and on every reference the rig can follow."""
    return followed_reference(reference, feasibility.followed)


def planned_reference(reference: Reference, feasibility: Check) -> Reference:
    """The reference the MPC tracks: the rig's (:func:`rig_reference`), with the check's plan of
    the offsets when there is one."""
    followed = rig_reference(reference, feasibility)
    plan = feasibility.plan
    return followed if plan is None else followed.with_offsets(plan.xb, plan.xb_rate)


def initial_positions(reference: Reference, feasibility: Check | None,
                      offsets: np.ndarray | None = None, travel_m: float | None = None) -> np.ndarray:
    """(3n,) the rig at rest on the reference's first sample.

    Offsets: ``offsets`` (n,) when given and they keep every margin ≥ 0 at the first sample (a
    rehearsal never starts in a collision: offsets that collide there are not taken); else the
    reference's planned ones when it carries a plan; else zero where zero keeps every margin ≥ 0
    at the first sample; else, given the slider travel ``travel_m`` [m], the first sample's best
    offsets (:meth:`~gravcomp.pipeline.axes.UnitLayout.best_offsets`: a check without a plan may
    start its schedule on margins of 0); else the check's
    (:attr:`~gravcomp.pipeline.feasibility.Feasibility.first_offsets_m`)."""
    lay = reference.layout
    if offsets is not None and feasibility is not None:
        xc0 = reference.position[0, :, 0]
        asked = np.asarray(offsets, dtype=float)
        if lay.margins(xc0 - asked, asked, feasibility.f_m[0]).min() < 0:
            offsets = None
    if offsets is not None:
        xb = np.asarray(offsets, dtype=float)
    elif reference.offsets is not None:
        xb = reference.offsets[0]
    elif feasibility is None or feasibility.zero_offset_margins_m[0].min() >= 0:
        xb = np.zeros(lay.n_units)
    elif travel_m is not None:
        xb = lay.best_offsets(reference.position[0, :, 0], feasibility.f_m[0], travel_m)[1]
    else:
        xb = feasibility.first_offsets_m
    out = np.zeros(lay.n_axes)
    out[lay.xb] = xb
    out[lay.xa] = reference.position[0, :, 0] - xb
    out[lay.za] = reference.position[0, :, 2]
    return out


def state_log(position: np.ndarray, f: np.ndarray, layout: UnitLayout = THREE_UNITS) -> tuple[np.ndarray, np.ndarray]:
    """(K, 3n−4) the offsets and balance states (``s7 … s11`` for three units) and (K, 3n−5)
    margins from axis positions (K, 3n) and f (K, n−1)."""
    xb = position[:, layout.xb]
    m = layout.margins(position[:, layout.xa], xb, f)
    balance = [m[:, i] - m[:, j] for i, j in layout.balance_pairs()]
    return np.column_stack([xb, *balance]), m


BRAKE_MAX_S = 30.0
"""Longest a protective stop's braking is simulated [s] (every axis is at rest long before)."""


def run(campaign: Campaign, reference: Reference, controller: Controller, plant: PlantProtocol,
        f: np.ndarray, name: str = "mpc",
        progress: Callable[[int, int], None] | None = None, steps: int | None = None,
        faults: tuple[Fault, ...] = (), balance_bound_m: float | None = None,
        arm: SimulatedArm | None = None) -> ControllerRun:
    """Run the closed loop over the reference (or its first ``steps`` samples): any controller
    with ``reset`` and ``step(measurement) -> command`` (:class:`Controller`) on any plant
    (:class:`PlantProtocol`), under the supervisor (:mod:`gravcomp.mpc.supervisor`). The loop owns
    the log: it times every step and counts the paths the steps report. ``f``: (K, n−1) the
    reference's boundaries of the pairs [m] (``[f31, f53]`` for three units).

    ``faults`` are injected (:class:`gravcomp.mpc.faults.FaultyPlant` around the plant; the
    ``solver-fail`` windows through the controller's ``set_solver_fault`` hook, when it has one).
    ``balance_bound_m``: the plan's balance bound (:func:`gravcomp.pipeline.plan.balance_bound`),
    reported beside the run's balance. When the supervisor stops the rig (a margin could fall below
    its floor within the braking distance, the controller has no safe command or fails), the arm is
    halted (the reference freezes), every axis brakes at its limit and the log goes on until the
    rig is at rest: the margins through the braking are the plant's true ones. The protective stop
    is recorded (time, reason, the last state whose margins were ≥ the floor, the rest state).

    ``arm``: the arm as it really moves (:class:`gravcomp.mpc.arm.SimulatedArm`; None: exactly as
    planned). With it the loop runs until the arm has finished, each measurement carries the
    rig's estimate of the arm's progress (``k``) and its deviation from the reference
    (:class:`gravcomp.mpc.arm.ArmTracker`), and tracking error, margins and the supervisor's
    boundaries are the true arm's.
    """
    from gravcomp.mpc.faults import FaultyPlant, fault_figures, solver_fault

    T = campaign.rig.period_s
    lay = reference.layout
    tracker = None
    if arm is not None:   # the true arm's boundaries; the rig's estimate of where it is
        f = arm.f(campaign.rig)
        tracker = ArmTracker(reference, arm.settings.measurement_latency_s, T, arm.settings.measurement_noise_m)
        tracker.start(arm.measure(0))
        arm_x, arm_z = arm.position[:, :, 0], arm.position[:, :, 2]
    else:
        arm_x, arm_z = reference.position[:, :, 0], reference.position[:, :, 2]
    K = len(arm_x) if steps is None else min(steps, len(arm_x))
    f = np.asarray(f, dtype=float).reshape(-1, lay.n_units - 1)
    start_positions = np.array(plant.true_positions, dtype=float)
    supervisor = Supervisor(campaign.rig, campaign.supervisor, f[:K], start_positions,
                            campaign.plant.noise_std_m, campaign.plant.encoder_resolution_m, lay)
    if faults:
        plant = FaultyPlant(plant, faults, lay)
    faultable = controller if isinstance(controller, AcceptsSolverFaults) else None
    hook = solver_fault(faults) if faultable is not None else None
    if faultable is not None and hook is not None:   # this run's solver-fail windows, cleared after it
        faultable.set_solver_fault(hook)
    description = controller.describe() if isinstance(controller, Describes) else ControllerDescription(CUSTOM_PATH)
    command, position = np.zeros((K, lay.n_axes)), np.zeros((K, lay.n_axes))
    buffers = _StepBuffers(K)
    measurement = plant.measure()
    last = start_positions.copy()
    every = max(1, K // 200)
    decision = None
    error: Exception | None = None
    clock = time.perf_counter
    start = clock()
    for k in range(K):
        position[k] = plant.true_positions
        interlock = plant.interlock()
        if arm is not None and tracker is not None:   # where the rig sees the arm
            seen = tracker.update(arm.measure(k))
            measurement = Measurement(k=seen.k, t_s=measurement.t_s, positions_m=measurement.positions_m,
                                      valid=measurement.valid, deviation_m=seen.deviation_m, progress=seen.progress)
            if seen.lost_m is not None:   # the rig would follow an arm that is not there
                decision = supervisor.failed(k, interlock, f"the arm is lost: an interface measured "
                                             f"{1e3 * seen.lost_m:.1f} mm from where the tracker puts it for "
                                             f"{LOCK_LOSS_PERIODS} periods")
        elif measurement.k != k:   # the loop's index, whatever the plant counts
            measurement = dataclasses.replace(measurement, k=k)
        t0 = clock()
        if decision is None:
            try:
                out = as_command(controller.step(measurement))
            except Exception as exc:   # a controller that fails is stopped, never trusted again
                error = exc
                decision = supervisor.failed(k, interlock, f"the controller failed: {type(exc).__name__}: {exc}")
            else:
                buffers.put(k, out.info, 1e3 * (clock() - t0))
                proposed = out.positions_m
                decision = supervisor.check(k, interlock, last, proposed, out.info is not None and out.info.unsafe)
        if decision is not None:
            plant.brake()
            K = k + 1
            command, position = command[:K], position[:K]
            command[k] = last
            break
        command[k] = proposed   # a copy: the controller may reuse its buffer
        last = command[k]
        measurement = plant.step(last)
        if progress is not None and k % every == 0:
            progress(k, K)
    wall = clock() - start
    if faultable is not None and hook is not None:
        faultable.set_solver_fault(None)
    controlled = K - (decision is not None)
    f = f[:K]
    t_s = reference.t_s[:K] if arm is None else T * np.arange(K)
    ref_x, ref_z = arm_x[:K], arm_z[:K]
    if decision is not None:   # brake to rest, the arm halted: reference and f frozen at the stop
        braking = []
        for _ in range(round(BRAKE_MAX_S / T)):
            plant.step(last)
            braking.append(np.array(plant.true_positions, dtype=float))
            if plant.at_rest:
                break
        n = len(braking)
        position = np.vstack([position, *braking])
        command = np.vstack([command, np.tile(last, (n, 1))])
        t_s = np.concatenate([t_s, t_s[-1] + T * np.arange(1, n + 1)])
        ref_x, ref_z = (np.vstack([r, np.tile(r[-1], (n, 1))]) for r in (ref_x, ref_z))
        f = np.vstack([f, np.tile(f[-1], (n, 1))])
    states, m = state_log(position, f, lay)
    log = RehearsalLog(t_s=t_s, ref_x=ref_x, ref_z=ref_z, command=command, position=position, states=states,
                       margins=m, controlled=controlled, layout=lay, **buffers.columns(controlled, len(t_s)))
    counts = log.counts()
    if decision is not None and error is None:   # the stop step's flags count; its path was not taken
        for i, (_, count) in enumerate(STEP_FLAGS):
            counts[count] += int(buffers.flags[K - 1, i])
        counts["failures"] += int(buffers.path[K - 1] == "fallback")   # a failed solve, though not sent
    best = lay.best_margin(ref_x[:controlled], f[:controlled], campaign.rig.slider_travel_m)
    efficiency = margin_efficiency(m[:controlled].min(axis=1), best, campaign.plan.margin_target_m)
    worst_error = np.maximum(np.abs(log.error_x).max(axis=1), np.abs(log.error_z).max(axis=1))[:controlled]
    figures = SupervisorFigures(floor_mm=1e3 * campaign.supervisor.floor_m,
                                delay_max_s=campaign.supervisor.delay_max_s,
                                lag_learnt_s=supervisor.lag_shown_s or None, lag_used_max_s=supervisor.lag_max_used_s)
    stop = None if decision is None else _stop_record(decision, log, campaign.supervisor.floor_m)
    dist = disturbance(log, reference, campaign, campaign_model(campaign))
    torque = None if dist is None else dist.torque_Nm
    result = metrics(log, wall, description, counts, efficiency, balance_bound_m,
                     tuple(fault_figures(f, log, worst_error, torque) for f in faults), figures, stop)
    if dist is not None:
        result = dataclasses.replace(
            result, disturbance_torque_Nm={n: Peak.of(dist.torque_Nm[:, j]) for j, n in enumerate(dist.joint_names)},
            tilt_force_N={f"sp{u}": Peak.of(np.linalg.norm(dist.force_N[:, i], axis=1))
                          for i, u in enumerate(dist.units)})
    return ControllerRun(name=name, preset=description.preset, log=log, metrics=result, counts=counts, error=error,
                         disturbance=dist)


def _stop_record(decision: StopDecision, log: RehearsalLog, floor_m: float) -> ProtectiveStop:
    """The protective stop: why and when, the last state whose true margins were all ≥ the floor,
    the margins through the braking and the state at rest."""
    k = decision.k
    ok = np.flatnonzero(log.margins[: k + 1].min(axis=1) >= floor_m)
    safe = None if len(ok) == 0 else int(ok[-1])
    through = log.margins[k:]

    lay = log.layout

    def state(row: int) -> dict[str, float]:
        return dict(zip(lay.axis_names, map(float, log.position[row]), strict=True))

    return ProtectiveStop(
        t_s=decision.t_s, reason=decision.reason, margin=decision.margin or None,
        predicted_margin_mm=None if not np.isfinite(decision.predicted_m) else 1e3 * decision.predicted_m,
        lag_s=decision.lag_s, min_margin_through_braking_mm=1e3 * float(through.min()),
        at_rest_t_s=float(log.t_s[-1]), rest_state_m=state(-1),
        last_safe_t_s=None if safe is None else float(log.t_s[safe]),
        last_safe_margins_mm=None if safe is None else dict(zip(lay.margin_names, map(float, 1e3 * log.margins[safe]),
                                                                strict=True)),
        last_safe_state_m=None if safe is None else state(safe))


def _spread(values: np.ndarray) -> Spread:
    """Max |value| and std of a series [m], in mm."""
    if len(values) == 0:
        return Spread(max=0.0, std=0.0)
    return Spread(max=float(np.abs(values).max() * 1e3), std=float(values.std() * 1e3))


def metrics(log: RehearsalLog, wall_time_s: float, description: ControllerDescription, counts: dict[str, int],
            efficiency: MarginEfficiency, balance_bound_m: float | None, faults: tuple[FaultFigures, ...],
            supervisor: SupervisorFigures, stop: ProtectiveStop | None) -> Metrics:
    """The run's :class:`Metrics` from its log and the loop's counts."""
    K = log.controlled
    lay = log.layout
    err = {}
    for i, u in enumerate(lay.units):
        err[f"xc{u}"] = _spread(log.error_x[:K, i])
    for i, u in enumerate(lay.units):
        err[f"zc{u}"] = _spread(log.error_z[:K, i])
    states = {name: _spread(log.states[:K, j]) for j, name in enumerate(lay.offset_state_names)}
    steps = np.asarray(log.step_ms[:K])
    return Metrics(
        steps=K, braking_steps=len(log.t_s) - K, wall_time_s=wall_time_s, preset=description.preset,
        qp_solver=description.qp_solver, tracking_error_mm=err, states_mm=states,
        min_margin_mm={name: float(log.margins[:, j].min() * 1e3) for j, name in enumerate(lay.margin_names)},
        negative_margin_samples=int(np.count_nonzero(log.margins.min(axis=1) < 0)),
        solver=SolverUse(fast_path_share=counts["fast"] / K if K else 0.0, qp_solves=counts["qp"],
                         failures=counts["failures"], fallbacks=counts["fallback"],
                         safety_corrections=counts["safety_corrections"], unsafe_commands=counts["unsafe"],
                         relaxed_margin_steps=counts["relaxed"], margins_dropped_steps=counts["margins_dropped"],
                         correction_yielded_steps=counts["correction_yielded"],
                         guard_braked_steps=counts["guard_braked"]),
        step_time_ms=StepTimes(p50=float(np.percentile(steps, 50)), p99=float(np.percentile(steps, 99)),
                               max=float(steps.max())) if K else StepTimes(p50=0.0, p99=0.0, max=0.0),
        margin_efficiency=efficiency, balance_bound_mm=None if balance_bound_m is None else 1e3 * balance_bound_m,
        faults=faults, supervisor=supervisor, protective_stop=stop)


def make_controller(name: str, campaign: Campaign, reference: Reference, feasibility: Check,
                    preset: str | None = None) -> Controller:
    """One of :data:`CONTROLLERS` for the campaign: the MPC tracks the check's plan (its offsets
    and balance, :func:`planned_reference`); the baselines keep their own offsets."""
    from gravcomp.mpc.controller import MPCController
    from gravcomp.mpc.pid import PIDController
    from gravcomp.mpc.reactive import ReactiveController
    from gravcomp.mpc.spread import SpreadController

    if name == "mpc":
        return MPCController(campaign, planned_reference(reference, feasibility), preset=preset)
    followed = rig_reference(reference, feasibility)
    if name == "pid":
        return PIDController(campaign, followed)
    if name == "reactive":
        return ReactiveController(campaign, followed)
    if name == "spread":
        return SpreadController(campaign, followed)
    raise InputError("controllers", name, f"one of {', '.join(CONTROLLERS)}")


PlantFactory = Callable[[Campaign, np.ndarray], PlantProtocol]
"""Makes each controller its own plant: ``plant(campaign, initial_positions_m)``, the rig at rest at
``initial_positions_m`` (3n,) [m]."""


def simulated_plant(campaign: Campaign, initial_m: np.ndarray) -> PlantProtocol:
    """The default :data:`PlantFactory`: the campaign's simulated rig (:class:`Plant`)."""
    return Plant.for_campaign(campaign, initial_m)


def start_positions(controller: Controller, reference: Reference, feasibility: Check,
                    travel_m: float | None = None) -> np.ndarray:
    """(3n,) where the rig starts for a controller, at rest on the first sample: on the offsets the
    controller asks for (its optional ``start_offsets()`` hook: the MPC on its plan's, the spread
    baseline on its layout), else zero offsets where zero keeps every margin ≥ 0, else the first
    sample's best offsets for the slider travel ``travel_m`` [m] (the feasibility schedule's
    without it) (:func:`initial_positions`)."""
    offsets = controller.start_offsets() if isinstance(controller, ChoosesStart) else None
    return initial_positions(reference, feasibility, offsets, travel_m)


def rehearse_controller(name: str, controller: Controller, campaign: Campaign, reference: Reference,
                        feasibility: Check, faults: tuple[Fault, ...] = (), steps: int | None = None,
                        progress: Callable[[int, int], None] | None = None,
                        plant: PlantFactory = simulated_plant) -> ControllerRun:
    """The closed loop of one controller on a fresh plant from ``plant``, started at rest on the
    first sample where the controller wants it (:func:`start_positions`), under the supervisor.

    Raises:
        InputError: the factory's plant lacks a :class:`PlantProtocol` method, or a fault needs
            the simulated plant's health controls and the plant has none.
    """
    start = start_positions(controller, reference, feasibility, campaign.rig.slider_travel_m)
    arm = None if campaign.arm.nominal else SimulatedArm(reference, campaign.arm, campaign.rig.period_s,
                                                          campaign.plant.seed)
    if arm is not None:   # the rig starts above the arm as it really is (measured before the start)
        lay = reference.layout
        start[lay.xa] += arm.position[0, :, 0] - reference.position[0, :, 0]
        start[lay.za] += arm.position[0, :, 2] - reference.position[0, :, 2]
    controller.reset(start)
    plan = feasibility.plan
    # the balance bound, where the check computed one (three units; −inf otherwise)
    bound = plan.balance_bound_m if plan is not None and np.isfinite(plan.balance_bound_m) else None
    rig = plant(campaign, start)
    if not isinstance(rig, PlantProtocol):
        missing = [m for m in ("true_positions", "at_rest", "measure", "interlock", "step", "brake")
                   if not hasattr(rig, m)]
        raise InputError("plant", type(rig).__name__, f"a plant with {', '.join(missing)} (gravcomp.PlantProtocol)")
    return run(campaign, reference, controller, rig, feasibility.f_m, name=name, progress=progress, steps=steps,
               faults=faults, balance_bound_m=bound, arm=arm)
