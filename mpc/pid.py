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

from gravcomp.mpc.estimator import Estimator
from gravcomp.mpc.interface import Command, ControllerDescription, Measurement, StepInfo, clip, rate_limited
from gravcomp.mpc.safety import SafetyLayer
from gravcomp.pipeline.axes import AxisArrays, tracked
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

    def reset(self, command: np.ndarray) -> None:
        self.u_prev = np.asarray(command, dtype=float).copy()
        self.du_prev = np.zeros(self.unit_layout.n_axes)
        self.integral = np.zeros(2 * self.unit_layout.n_units)
        self.cv_prev: np.ndarray | None = None
        self._last_target: np.ndarray | None = None
        self.estimator = Estimator(self.safety.delay_steps, self.u_prev)

    def _limit(self, u: np.ndarray) -> np.ndarray:
        return clip(rate_limited(u, self.u_prev, self.du_prev, self.du_max, self.ddu_max), self.u_min, self.u_max)

    def _offset_step(self, xb: np.ndarray, X: np.ndarray, k: int) -> np.ndarray:
        """Move the offsets toward ``xb`` (N,) only as fast as both the winch and its beam allow,
        the beam carrying ``X − xb`` (speed per period, acceleration per period²), at sample k."""
        a, b = self.XA, self.XB
        prev, dprev = self.u_prev[b], self.du_prev[b]
        dX = X - (self.u_prev[a] + prev)
        dxa_prev = self.du_prev[a]
        speed = self.du_max[b]
        if self.safety.envelope is not None:
            # four or more units: approach the target on a braking curve at ARRIVAL_ACCEL_SHARE of
            # the winch's acceleration, plus the target's own motion per period, so that the winches
            # arrive slowly where the target stands and keep up where it moves
            centre = np.mean(self.safety.bounds(k), axis=0)      # where the envelope itself goes
            moved = np.zeros_like(xb) if self._last_target is None else np.abs(centre - self._last_target)
            self._last_target = centre
            curve = np.sqrt(2 * ARRIVAL_ACCEL_SHARE * self.ddu_max[b] * np.abs(xb - prev))
            speed = np.minimum(speed, curve + moved)
        lo = np.maximum.reduce([-speed, dX - self.du_max[a], dprev - self.ddu_max[b],
                                dX - dxa_prev - self.ddu_max[a]])
        hi = np.minimum.reduce([speed, dX + self.du_max[a], dprev + self.ddu_max[b],
                                dX - dxa_prev + self.ddu_max[a]])
        return prev + clip(xb - prev, lo, np.maximum(lo, hi))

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
        cv = tracked(y)
        e = self.r[k] - cv
        if measurement.deviation_m is not None:   # the arm where the rig measures it, not the plan
            e = e + measurement.deviation_m.reshape(-1)
        dcv = np.zeros(len(cv)) if self.cv_prev is None else (cv - self.cv_prev) / self.T
        self.cv_prev = cv
        g = self.gains
        out6 = self.u_ff[k] + g.kp * e + self.integral - g.kd * dcv
        xb = self.offsets(k, out6[0::2])
        # the safety layer's look-ahead floors, applied here so that the offsets never fight it
        xb = self.safety.target(k, xb, keep=self.keeps_layout)
        xb = self._offset_step(xb, out6[0::2], k)
        command = np.empty(len(self.u_prev))
        command[XB] = xb
        command[XA] = out6[0::2] - xb
        command[ZA] = out6[1::2]
        command = self.safety.correct(command, k, self.u_prev, self.du_prev, rec)
        command = self._limit(command)
        # anti-windup by back-calculation: where what was sent differs from the PID's own command,
        # the integral takes up the difference instead of integrating the error further
        sent = np.empty(len(cv))
        sent[0::2] = command[XA] + command[XB]
        sent[1::2] = command[ZA]
        gap = sent - out6
        self.integral = self.integral + np.where(np.abs(gap) > WINDUP_TOL_M, gap, g.ki * self.T * e)
        self.du_prev = command - self.u_prev
        self.u_prev = command
        self.estimator.sent(command)
        return Command(command, rec)
