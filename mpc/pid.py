"""The paper's comparison controller (§4.3.1): per-axis PID tracking through the same plant.

Each of the 3N axes (nine for three units) follows its own reference: the beams the interfaces' x with the winch
offsets held at zero, the sliders the interfaces' z, the winches zero. Per axis

    u_k = u_ff,k + Kp e_k + I_k − Kd (y_k − y_{k−1}) / T,     I_{k+1} = I_k + Ki T e_k

with ``e = r − y`` on the measurement ``y``, the velocity feed-forward ``u_ff = r + τ ṙ`` (the
reference's ``u_P``), derivative on the measurement (no kick on reference steps) and anti-windup by
back-calculation (where the command sent differs from the PID's — clipped by the axis's speed or
acceleration, or moved by the safety layer — the integral takes up the difference instead of
integrating further). The
paper's safety layer stays active, with its look-ahead (:mod:`gravcomp.mpc.safety`), so the PID run
cannot collide; its corrections are counted.

Tuning (:func:`tune`) is the SIMC rule (Skogestad 2003) for a first-order-plus-dead-time axis
``e^{−θs} / (τ₁ s + 1)`` with θ the campaign's delay and τ₁ the plant's servo lag, tight closed-loop
time constant τ_c = θ: ``Kp = τ₁ / (τ_c + θ)``, ``Ti = min(τ₁, 4 (τ_c + θ))``, ``Ki = Kp / Ti`` — for
τ₁ → 0 the limit ``Kp = 0``, ``Ki = 1 / (τ_c + θ)`` (integral action on a pure delay). SIMC gives no
derivative for a first-order axis (``Kd = 0``); the term is there for campaigns that set one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from gravcomp.mpc.estimator import Estimator
from gravcomp.mpc.interface import Command, ControllerDescription, Measurement, StepInfo, clip
from gravcomp.mpc.safety import SafetyLayer
from gravcomp.pipeline.axes import AxisArrays
from gravcomp.pipeline.campaign import Campaign
from gravcomp.pipeline.collision import pair_boundaries
from gravcomp.pipeline.reference import Reference

WINDUP_TOL_M = 1e-9
"""A sent command further than this from the PID's own stops the integral from winding up [m]."""

ARRIVAL_ACCEL_SHARE = 0.5
"""Four or more units: the offsets approach their target on a braking curve at this share of the
winch's acceleration [-] (plus the target's own motion)."""

BACK_OFF_SPEED_SHARE = 0.5
"""Offsets the safety layer moved return to zero at this share of the winch speed [-]."""


@njit(cache=True, inline="always")
def _max(a: float, b: float) -> float:
    """``np.maximum(a, b)`` of two floats, by its rule (a NaN ``a`` propagates; of two equal, ``b``)."""
    return a if (a > b or a != a) else b


@njit(cache=True, inline="always")
def _min(a: float, b: float) -> float:
    """``np.minimum(a, b)`` of two floats, by its rule."""
    return a if (a < b or a != a) else b


@njit(cache=True)
def _pid_law(y: np.ndarray, r_k: np.ndarray, dev: np.ndarray, has_dev: bool, cv_prev: np.ndarray,
             has_prev: bool, u_ff_k: np.ndarray, kp: float, kd: float, integral: np.ndarray,
             T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The PID law of :meth:`PIDController.step` (compiled, numba; the same sums in the same
    order): at the positions ``y`` (3N,) [m] the tracked ``cv`` (2N,) ``[X1, Z1, …]``, the error
    ``e = r_k − cv (+ dev)`` and ``u_ff + Kp e + I − Kd (cv − cv_prev)/T`` (the last term zero
    without ``cv_prev``)."""
    n2 = r_k.shape[0]
    cv, e, out = np.empty(n2), np.empty(n2), np.empty(n2)
    for u in range(n2 // 2):
        cv[2 * u] = y[3 * u] + y[3 * u + 1]
        cv[2 * u + 1] = y[3 * u + 2]
    for j in range(n2):
        ej = r_k[j] - cv[j]
        if has_dev:
            ej = ej + dev[j]
        e[j] = ej
        dcv = (cv[j] - cv_prev[j]) / T if has_prev else 0.0
        out[j] = ((u_ff_k[j] + kp * ej) + integral[j]) - kd * dcv
    return cv, e, out


@njit(cache=True)
def _offsets_within(xb: np.ndarray, X: np.ndarray, u_prev: np.ndarray, du_prev: np.ndarray, XA: np.ndarray,
                    XB: np.ndarray, du_max: np.ndarray, ddu_max: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """:meth:`PIDController._offset_step`'s limits (compiled, numba; the same sums): each offset
    moved toward ``xb`` (N,) by at most ``speed`` (N,) and the winch's acceleration, its beam
    carrying ``X − xb`` within the beam's speed and acceleration [m per period, per period²]."""
    n = XB.shape[0]
    out = np.empty(n)
    for i in range(n):
        a, b = XA[i], XB[i]
        prev, dprev = u_prev[b], du_prev[b]
        dX = X[i] - (u_prev[a] + prev)
        dxa_prev = du_prev[a]
        lo = _max(_max(_max(-speed[i], dX - du_max[a]), dprev - ddu_max[b]), (dX - dxa_prev) - ddu_max[a])
        hi = _min(_min(_min(speed[i], dX + du_max[a]), dprev + ddu_max[b]), (dX - dxa_prev) + ddu_max[a])
        out[i] = prev + _min(_max(xb[i] - prev, lo), _max(lo, hi))
    return out


@njit(cache=True)
def _pid_sent(command: np.ndarray, u_prev: np.ndarray, du_prev: np.ndarray, du_max: np.ndarray,
              ddu_max: np.ndarray, u_min: np.ndarray, u_max: np.ndarray, out: np.ndarray, e: np.ndarray,
              integral: np.ndarray, kiT: float, XA: np.ndarray, XB: np.ndarray,
              ZA: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The end of :meth:`PIDController.step` (compiled, numba; the same sums): ``command`` (3N,)
    rate-limited (:func:`~gravcomp.mpc.interface.rate_limited`) and clipped to the travel, and the
    integral (2N,) after back-calculation: where what is sent differs from the PID's ``out`` by
    more than :data:`WINDUP_TOL_M`, that difference, else ``Ki T e``."""
    na = command.shape[0]
    limited = np.empty(na)
    for j in range(na):
        step = _min(_max(command[j] - u_prev[j], du_prev[j] - ddu_max[j]), du_prev[j] + ddu_max[j])
        moved = u_prev[j] + _min(_max(step, -du_max[j]), du_max[j])
        limited[j] = _min(_max(moved, u_min[j]), u_max[j])
    new = np.empty(integral.shape[0])
    for u in range(XA.shape[0]):
        for j, sent in ((2 * u, limited[XA[u]] + limited[XB[u]]), (2 * u + 1, limited[ZA[u]])):
            gap = sent - out[j]
            new[j] = integral[j] + (gap if abs(gap) > WINDUP_TOL_M else kiT * e[j])
    return limited, new


@dataclass(frozen=True)
class PIDGains:
    """Gains of one axis: ``kp`` [-], ``ki`` [1/s], ``kd`` [s]."""

    kp: float
    ki: float
    kd: float = 0.0


def tune(delay_s: float, servo_lag_s: float) -> PIDGains:
    """SIMC PI(D) gains for a first-order-plus-dead-time axis (see the module docstring)."""
    theta = delay_s
    tau_c = theta
    if servo_lag_s <= 0.0:
        return PIDGains(kp=0.0, ki=1.0 / (tau_c + theta))
    kp = servo_lag_s / (tau_c + theta)
    ti = min(servo_lag_s, 4.0 * (tau_c + theta))
    return PIDGains(kp=kp, ki=kp / ti)


class PIDController:
    """Per-axis PID with velocity feed-forward and the safety layer.

    The controlled variables are the units' global x (``xa + xb``, commanded through the beam) and
    the sliders' z; the winch offsets are commanded directly (:meth:`offsets` — zero here).

    Args:
        campaign, reference. gains: override of the tuned gains. feed_forward: use ``u_P`` (True)
        or the bare reference (False, for tests of the loop).
    """

    preset = "pid"
    """The name its steps are logged under (the path), and its preset in the metrics."""

    keeps_layout = False
    """Four or more units: its offsets stay where it wants them wherever they meet the safety
    layer's look-ahead (a layout held on purpose), instead of moving into the look-ahead's room."""

    def __init__(self, campaign: Campaign, reference: Reference, gains: PIDGains | None = None,
                 feed_forward: bool = True) -> None:
        rig = campaign.rig
        self.T = rig.period_s
        self.gains = gains or tune(rig.delay_s, campaign.plant.servo_lag_s)
        self.K = reference.samples
        self.unit_layout = lay = reference.layout
        self.XA, self.XB, self.ZA = lay.xa, lay.xb, lay.za
        n = lay.n_units
        self.r = np.zeros((self.K, 2 * n))             # [X1, Z1, X3, Z3, X5, Z5] for three units
        self.r[:, 0::2] = reference.position[:, :, 0]
        self.r[:, 1::2] = reference.position[:, :, 2]
        # the units' own feed-forward xc + τ ẋc (a plan's offsets are not the baselines')
        u_P = reference.without_offsets().u_P
        self.u_ff = u_P[:, lay.xa_za] if feed_forward else self.r.copy()
        lim = AxisArrays.of(rig, lay)
        self.u_min, self.u_max = lim.lower, lim.upper
        self.du_max, self.ddu_max = lim.speed * self.T, lim.accel * self.T**2
        f = pair_boundaries(reference.position[:, :, 2], reference.velocity[:, :, 2], rig)
        self.safety = SafetyLayer(rig, f, rig.delay_steps, reference.position[:, :, 0],
                                  clearance_m=campaign.controller.clearance_m,
                                  stop_lag_s=campaign.supervisor.delay_max_s, layout=lay)
        start = np.zeros(lay.n_axes)
        start[self.XA], start[self.ZA] = self.u_ff[0, 0::2], self.u_ff[0, 1::2]
        self.reset(start)
        self._warm_up()

    def _warm_up(self) -> None:
        """Load the step's compiled kernels (numba: from ``__pycache__``, or compiled the first
        time) with the types the steps call them with, so that the first step is timed as every
        other (loading them there took 17 ms, compiling them 1 s: a step-time overrun in every
        report). Pure calls on the rig at rest: no state changes."""
        n2 = 2 * self.unit_layout.n_units
        rest = np.zeros(n2)
        _, e, out = _pid_law(self.u_prev, self.r[0], rest, False, rest, False, self.u_ff[0], 0.0, 0.0, rest, self.T)
        xb = np.ascontiguousarray(self.u_prev[self.XB])
        _offsets_within(xb, np.ascontiguousarray(out[0::2]), self.u_prev, self.du_prev, self.XA, self.XB,
                        self.du_max, self.ddu_max, np.ascontiguousarray(self.du_max[self.XB]))
        _pid_sent(self.u_prev, self.u_prev, self.du_prev, self.du_max, self.ddu_max, self.u_min, self.u_max, out, e,
                  rest, 0.0, self.XA, self.XB, self.ZA)

    def reset(self, command: np.ndarray) -> None:
        self.u_prev = np.asarray(command, dtype=float).copy()
        self.du_prev = np.zeros(self.unit_layout.n_axes)
        self.integral = np.zeros(2 * self.unit_layout.n_units)
        self.cv_prev: np.ndarray | None = None
        self._last_target: np.ndarray | None = None
        self.estimator = Estimator(self.safety.delay_steps, self.u_prev)
        self._no_deviation = np.zeros(2 * self.unit_layout.n_units)   # _pid_law: the arm on its reference

    def _offset_step(self, xb: np.ndarray, X: np.ndarray, k: int) -> np.ndarray:
        """Move the offsets toward ``xb`` (N,) only as fast as both the winch and its beam allow,
        the beam carrying ``X − xb`` (speed per period, acceleration per period²), at sample k
        (:func:`_offsets_within`)."""
        b = self.XB
        speed = self.du_max[b]
        if self.safety.envelope is not None:
            # four or more units: approach the target on a braking curve at ARRIVAL_ACCEL_SHARE of
            # the winch's acceleration, plus the target's own motion per period, so that the winches
            # arrive slowly where the target stands and keep up where it moves
            prev = self.u_prev[b]
            centre = np.mean(self.safety.bounds(k), axis=0)      # where the envelope itself goes
            moved = np.zeros_like(xb) if self._last_target is None else np.abs(centre - self._last_target)
            self._last_target = centre
            curve = np.sqrt(2 * ARRIVAL_ACCEL_SHARE * self.ddu_max[b] * np.abs(xb - prev))
            speed = np.minimum(speed, curve + moved)
        # contiguous arrays: the types the kernel was loaded with (_warm_up)
        return _offsets_within(np.ascontiguousarray(xb, dtype=float), np.ascontiguousarray(X, dtype=float),
                               self.u_prev, self.du_prev, self.XA, b, self.du_max, self.ddu_max,
                               np.ascontiguousarray(speed, dtype=float))

    def offsets(self, k: int, X_command: np.ndarray) -> np.ndarray:
        """(N,) winch offset commands [m]: zero; where the safety layer has moved them, they return
        to zero at :data:`BACK_OFF_SPEED_SHARE` of the winch speed."""
        xb = self.u_prev[self.XB]
        rate = BACK_OFF_SPEED_SHARE * self.du_max[self.XB[0]]
        return xb - clip(xb, -rate, rate)

    def describe(self) -> ControllerDescription:
        """The baseline's name as its preset; no QP solver."""
        return ControllerDescription(self.preset)

    def step(self, measurement: Measurement) -> Command:
        """One control period: the command (3N,) [m] and how the step went."""
        XA, XB, ZA = self.XA, self.XB, self.ZA
        k = min(measurement.k, self.K - 1)
        rec = StepInfo(path=self.preset, status=self.preset)
        y, rec.estimated = self.estimator.positions(measurement)
        # the arm where the rig measures it (its deviation), not the plan
        dev = measurement.deviation_m
        g = self.gains
        deviation = self._no_deviation if dev is None else np.ascontiguousarray(dev, dtype=float).reshape(-1)
        before = self._no_deviation if self.cv_prev is None else self.cv_prev
        cv, e, out6 = _pid_law(np.ascontiguousarray(y, dtype=float), self.r[k], deviation, dev is not None, before,
                               self.cv_prev is not None, self.u_ff[k], g.kp, g.kd, self.integral, self.T)
        self.cv_prev = cv
        xb = self.offsets(k, out6[0::2])
        # the safety layer's look-ahead floors, applied here so that the offsets never fight it
        xb = self.safety.target(k, xb, keep=self.keeps_layout)
        xb = self._offset_step(xb, out6[0::2], k)
        command = np.empty(len(self.u_prev))
        command[XB] = xb
        command[XA] = out6[0::2] - xb
        command[ZA] = out6[1::2]
        command = self.safety.correct(command, k, self.u_prev, self.du_prev, rec)
        # within the drives' limits; anti-windup by back-calculation: where what was sent differs
        # from the PID's own command, the integral takes up the difference instead of integrating
        # the error further
        command, self.integral = _pid_sent(np.ascontiguousarray(command, dtype=float), self.u_prev, self.du_prev,
                                           self.du_max, self.ddu_max, self.u_min, self.u_max, out6, e, self.integral,
                                           g.ki * self.T, XA, XB, ZA)
        self.du_prev = command - self.u_prev
        self.u_prev = command
        self.estimator.sent(command)
        return Command(command, rec)
