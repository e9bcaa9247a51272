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
- ``reference-jump`` — unit 3's reference steps by ``jump_m`` (0.3 m) in x for the window, an
  infeasible segment.

:func:`fault_figures` says, for each fault, what happened, the worst margin, whether any margin
went negative over the whole run (and the worst during the window), the tracking error during and
after the window and the recovery time.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gravcomp.mpc.interface import Measurement
from gravcomp.mpc.plant import Plant
from gravcomp.pipeline.campaign import AXIS_NAMES, Fault
from gravcomp.pipeline.reference import Reference

CHANNEL_TEXT = {"controller": "the controller", "interlock": "the interlock",
                "both": "the controller and the interlock"}

RECOVERY_TOL_MM = 0.1
"""Tracking has recovered once every unit's error stays below this [mm] …"""

RECOVERY_HOLD_S = 1.0
"""… for this long [s]."""


def _mask(axis: str) -> np.ndarray:
    m = np.zeros(9, dtype=bool)
    if axis == "all":
        m[:] = True
    else:
        m[AXIS_NAMES.index(axis)] = True
    return m


def jumped_reference(reference: Reference, faults: tuple[Fault, ...]) -> Reference:
    """The reference with every ``reference-jump`` applied (unit 3's x steps by ``jump_m``)."""
    jumps = [f for f in faults if f.name == "reference-jump"]
    if not jumps:
        return reference
    position = reference.position.copy()
    for f in jumps:
        window = (reference.t_s >= f.start_s) & (reference.t_s < f.end_s)
        position[window, 1, 0] += f.jump_m
    return dataclasses.replace(reference, position=position)


class FaultInjector:
    """Applies the faults to the plant, the measurements and the controller, sample by sample."""

    def __init__(self, faults: tuple[Fault, ...], plant: Plant, controller) -> None:
        self.faults = faults
        self.plant = plant
        self.controller = controller
        self.nominal_delay_s = plant.delay_s
        self.T = plant.T
        if any(f.name == "solver-fail" for f in faults) and hasattr(controller, "solver_fault"):
            windows = [f for f in faults if f.name == "solver-fail"]
            controller.solver_fault = lambda t: any(f.active(t) for f in windows)

    def before_step(self, t_s: float) -> None:
        """Set the plant's state of health for the step from ``t_s``."""
        p = self.plant
        p.noise_scale = 1.0
        p.stuck = None
        p.speed_scale = np.ones(9)
        delay = self.nominal_delay_s
        for f in self.faults:
            if not f.active(t_s):
                continue
            if f.name == "noise-burst":
                p.noise_scale = f.factor_or_default
            elif f.name == "stuck-axis":
                p.stuck = _mask(f.axis_or_default) if p.stuck is None else p.stuck | _mask(f.axis_or_default)
            elif f.name == "slow-axis":
                p.speed_scale = np.where(_mask(f.axis_or_default), f.factor_or_default, p.speed_scale)
            elif f.name == "delay-mismatch":
                delay = f.delay_s
        if delay != p.delay_s:
            p.set_delay(delay)

    def _lost(self, m: Measurement, channels: tuple[str, ...]) -> Measurement:
        lost = np.zeros(9, dtype=bool)
        for f in self.faults:
            if f.name == "dropout" and f.channel in channels and f.active(m.t_s):
                lost |= _mask(f.axis_or_default)
        return dataclasses.replace(m, valid=~lost) if lost.any() else m

    def measurement(self, m: Measurement) -> Measurement:
        """The measurement as the controller receives it (dropouts mark axes as not reporting)."""
        return self._lost(m, ("controller", "both"))

    def interlock(self, m: Measurement) -> Measurement:
        """The interlock's measurement (blanked only by a dropout of its own channel)."""
        return self._lost(m, ("interlock", "both"))


def fault_figures(fault: Fault, t_s: np.ndarray, error: np.ndarray, margins: np.ndarray, records: list) -> dict:
    """What one fault did, from the rehearsal's log.

    Args: t_s (K,) the whole log, braking included; error (C,) worst |tracking error| over the
    units' x and z [m] of the C rows under control; margins (K, 4); records: the controller's C
    step records.
    """
    during_all = (t_s >= fault.start_s) & (t_s < fault.end_s)
    worst = float(margins.min())
    worst_during = float(margins[during_all].min()) if during_all.any() else None
    negative = int(np.count_nonzero(margins.min(axis=1) < 0))
    C = len(error)
    t_s = t_s[:C]
    during = during_all[:C]
    after = t_s >= fault.end_s
    recs = [r for r, d in zip(records, during, strict=False) if d]
    events = {"fallbacks": sum(r.path == "fallback" for r in recs), "estimated": sum(r.estimated for r in recs),
              "safety_corrections": sum(r.corrected for r in recs), "unsafe": sum(r.unsafe for r in recs)}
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
        "reference-jump": f"unit 3's reference stepped by {fault.jump_m:g} m",
    }[fault.name]
    return {"name": fault.name, "start_s": fault.start_s, "end_s": fault.end_s, "axis": fault.axis_or_default,
            "what_happened": what, "worst_margin_mm": 1e3 * worst, "negative_margin": bool(worst < 0),
            "negative_margin_samples": negative,
            "worst_margin_during_mm": None if worst_during is None else 1e3 * worst_during,
            "tracking_error_during_mm": 1e3 * float(error[during].max()) if during.any() else 0.0,
            "tracking_error_after_mm": 1e3 * float(error[after].max()) if after.any() else 0.0,
            "recovery_time_s": recovery, **events}
