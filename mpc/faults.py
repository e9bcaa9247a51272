"""Faults in a rehearsal: what goes wrong on the rig, injected on its own schedule.

- ``dropout`` — the measurements of one axis (or all) stop arriving at the controller (``channel``
  ``controller``, the default: it runs on its estimate, the command sent one delay ago, and counts
  it), at the interlock (``interlock``: the supervisor stops the rig, fail-safe) or both;
- ``noise-burst`` — measurement noise × ``factor`` (20) for the window;
- ``stuck-axis`` — one axis stops following its commands;
- ``delay-mismatch`` — the plant's delay is ``delay_s`` (0.02 s, any value, used as given) instead of
  the model's τ;
- ``slow-axis`` — an axis's speed limit drops to ``factor`` (0.2) of itself;
- ``solver-fail`` — the optimisation reports failure for the window (the controller falls back);
- ``reference-jump`` — unit 3's reference (the second unit's from the left, for any number of
  units) steps by ``jump_m`` (0.3 m) in x for the window, an
  infeasible segment: the arm jumps, the check plans along the reference as the rig can follow it
  (:mod:`gravcomp.pipeline.followable`) and the controllers track that.

:func:`fault_figures` says, for each fault, what happened, the worst margin, whether any margin
went negative over the whole run (and the worst during the window), the tracking error during and
after the window and the recovery time.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from gravcomp.mpc.interface import Measurement, PlantProtocol
from gravcomp.mpc.metrics import FaultFigures
from gravcomp.mpc.plant import Health
from gravcomp.pipeline.axes import THREE_UNITS, UnitLayout
from gravcomp.pipeline.campaign import Fault
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.reference import Reference

if TYPE_CHECKING:
    from gravcomp.mpc.rehearsal import RehearsalLog

CHANNEL_TEXT = {"controller": "the controller", "interlock": "the interlock",
                "both": "the controller and the interlock"}

RECOVERY_TOL_MM = 0.1
"""Tracking has recovered once every unit's error stays below this [mm] …"""

RECOVERY_HOLD_S = 1.0
"""… for this long [s]."""


def _mask(axis: str, layout: UnitLayout) -> np.ndarray:
    """(3n,) the axes a fault's ``axis`` names: one by name, or ``all``."""
    m = np.zeros(layout.n_axes, dtype=bool)
    if axis == "all":
        m[:] = True
    elif axis in layout.axis_names:
        m[layout.axis_names.index(axis)] = True
    else:
        raise InputError("faults", axis, f"all or one of {', '.join(layout.axis_names)}")
    return m


def jumped_reference(reference: Reference, faults: tuple[Fault, ...]) -> Reference:
    """The reference with every ``reference-jump`` applied (the second unit's x, unit 3's of the
    paper's rig, steps by ``jump_m``)."""
    jumps = [f for f in faults if f.name == "reference-jump"]
    if not jumps:
        return reference
    position = reference.position.copy()
    for f in jumps:
        window = (reference.t_s >= f.start_s) & (reference.t_s < f.end_s)
        position[window, 1, 0] += f.jump_m
    return dataclasses.replace(reference, position=position)


AXIS_FAULTS: tuple[str, ...] = ("dropout", "stuck-axis", "slow-axis")
"""The faults that act on one axis (or ``all``): their axis, given or default, must be the units'."""

PLANT_FAULTS: tuple[str, ...] = ("noise-burst", "stuck-axis", "slow-axis", "delay-mismatch")
"""The faults that act inside the plant: they need its health controls (:class:`HealthControls`)."""


@runtime_checkable
class HealthControls(Protocol):
    """What a plant needs for the plant-side faults (:class:`gravcomp.mpc.plant.Plant` has it)."""

    delay_s: float

    def set_health(self, health: Health) -> None: ...

    def set_delay(self, delay_s: float) -> None: ...


class FaultyPlant:
    """A plant with the faults applied: a :class:`gravcomp.mpc.interface.PlantProtocol` around
    another, and a measurement filter. Dropouts blank axes of the controller's measurement, the
    interlock's, or both (``valid`` False and the position NaN: what did not arrive is not there);
    they work on any plant. The plant-side faults (:data:`PLANT_FAULTS`) act through the plant's
    :class:`HealthControls` only, never through its private state.

    Each period's health is that of the fault windows at the period's start (the time of the last
    measurement): ``step(command)`` sets it, then steps the plant.

    Raises:
        InputError: a plant-side fault on a plant without health controls.
    """

    def __init__(self, plant: PlantProtocol, faults: tuple[Fault, ...], layout: UnitLayout = THREE_UNITS) -> None:
        self.layout = layout
        for f in faults:
            if f.axis or f.name in AXIS_FAULTS:
                _mask(f.axis_or_default, layout)   # an axis these units do not have is refused here
        inside = [f for f in faults if f.name in PLANT_FAULTS]
        if inside and not isinstance(plant, HealthControls):
            raise InputError("faults", inside[0].name, f"a plant with set_health and set_delay (the simulated "
                             f"gravcomp.Plant); {type(plant).__name__} has none")
        self.plant = plant
        self.faults = faults
        self.controls = plant if inside and isinstance(plant, HealthControls) else None
        self.nominal_delay_s = self.controls.delay_s if self.controls is not None else 0.0
        self.t_s = 0.0

    @property
    def true_positions(self) -> np.ndarray:
        return self.plant.true_positions

    @property
    def at_rest(self) -> bool:
        return self.plant.at_rest

    def brake(self) -> None:
        self.plant.brake()

    def _health(self, t_s: float) -> None:
        controls = self.controls
        if controls is None:
            return
        stuck: np.ndarray | None = None
        noise, speed = 1.0, np.ones(self.layout.n_axes)
        delay = self.nominal_delay_s
        for f in self.faults:
            if not f.active(t_s):
                continue
            if f.name == "noise-burst":
                noise = f.factor_or_default
            elif f.name == "stuck-axis":
                mask = _mask(f.axis_or_default, self.layout)
                stuck = mask if stuck is None else stuck | mask
            elif f.name == "slow-axis":
                speed = np.where(_mask(f.axis_or_default, self.layout), f.factor_or_default, speed)
            elif f.name == "delay-mismatch":
                delay = f.delay_s
        controls.set_health(Health(noise_scale=noise, stuck=stuck, speed_scale=speed))
        if delay != controls.delay_s:
            controls.set_delay(delay)

    def _lost(self, m: Measurement, channels: tuple[str, ...]) -> Measurement:
        lost = np.zeros(self.layout.n_axes, dtype=bool)
        for f in self.faults:
            if f.name == "dropout" and f.channel in channels and f.active(m.t_s):
                lost |= _mask(f.axis_or_default, self.layout)
        if not lost.any():
            return m
        return dataclasses.replace(m, positions_m=np.where(lost, np.nan, m.positions_m), valid=~lost)

    def measure(self) -> Measurement:
        """The measurement as the controller receives it (dropouts mark axes as not reporting)."""
        m = self.plant.measure()
        self.t_s = m.t_s
        return self._lost(m, ("controller", "both"))

    def interlock(self) -> Measurement:
        """The interlock's measurement (blanked only by a dropout of its own channel)."""
        return self._lost(self.plant.interlock(), ("interlock", "both"))

    def step(self, command: np.ndarray) -> Measurement:
        self._health(self.t_s)
        m = self.plant.step(command)
        self.t_s = m.t_s
        return self._lost(m, ("controller", "both"))


def solver_fault(faults: tuple[Fault, ...]) -> Callable[[float], bool] | None:
    """The ``solver-fail`` windows as the hook :meth:`set_solver_fault` takes (None: there are none)."""
    windows = [f for f in faults if f.name == "solver-fail"]
    if not windows:
        return None
    return lambda t_s: any(f.active(t_s) for f in windows)


def fault_figures(fault: Fault, log: RehearsalLog, error: np.ndarray,
                  torque_Nm: np.ndarray | None = None) -> FaultFigures:
    """What one fault did, from the rehearsal's log.

    Args: log: the whole log, braking included; error (C,) worst |tracking error| over the
    units' x and z [m] of the C rows under control; torque_Nm (rows, J): the joints' torques from
    the tilted cables, per row of the log (:mod:`gravcomp.mpc.disturbance`; None without tensions).
    """
    t_s, margins = log.t_s, log.margins
    during_all = (t_s >= fault.start_s) & (t_s < fault.end_s)
    worst = float(margins.min())
    worst_during = float(margins[during_all].min()) if during_all.any() else None
    negative = int(np.count_nonzero(margins.min(axis=1) < 0))
    C = len(error)
    t_s = t_s[:C]
    during = during_all[:C]
    after = t_s >= fault.end_s
    events = {"fallbacks": int(np.count_nonzero(log.path[:C][during] == "fallback")),
              "estimated": int(np.count_nonzero(log.estimated[:C][during])),
              "safety_corrections": int(np.count_nonzero(log.corrected[:C][during])),
              "unsafe": int(np.count_nonzero(log.unsafe[:C][during]))}
    recovery = None
    if after.any():
        ok = error[after] < RECOVERY_TOL_MM * 1e-3
        hold = max(1, round(RECOVERY_HOLD_S / (t_s[1] - t_s[0]))) if C > 1 else 1
        run = 0
        for i, good in enumerate(ok):
            run = run + 1 if good else 0
            if run >= hold:
                recovery = float(t_s[after][i - hold + 1] - fault.end_s)
                break
    what = {
        "dropout": f"{fault.axis_or_default} stopped reporting to {CHANNEL_TEXT[fault.channel]}"
                   + ("" if fault.channel == "interlock" else
                      f"; the controller ran on its estimate for {events['estimated']} steps"),
        "noise-burst": f"measurement noise ×{fault.factor_or_default:g}",
        "stuck-axis": f"{fault.axis_or_default} stopped following its commands",
        "delay-mismatch": f"the plant's delay was {fault.delay_s:g} s against the model's",
        "slow-axis": f"{fault.axis_or_default}'s speed limit fell to {fault.factor_or_default:g} of itself",
        "solver-fail": f"the optimisation failed; {events['fallbacks']} steps fell back",
        "reference-jump": f"unit {log.layout.units[1]}'s reference stepped by {fault.jump_m:g} m",
    }[fault.name]
    return FaultFigures(name=fault.name, start_s=fault.start_s, end_s=fault.end_s, axis=fault.axis_or_default,
                        what_happened=what, worst_margin_mm=1e3 * worst, negative_margin=bool(worst < 0),
                        negative_margin_samples=negative,
                        worst_margin_during_mm=None if worst_during is None else 1e3 * worst_during,
                        tracking_error_during_mm=1e3 * float(error[during].max()) if during.any() else 0.0,
                        tracking_error_after_mm=1e3 * float(error[after].max()) if after.any() else 0.0,
                        recovery_time_s=recovery, **events,
                        disturbance_torque_during_Nm=None if torque_Nm is None or not during_all.any()
                        else float(np.abs(torque_Nm[during_all]).max()))
