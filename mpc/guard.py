"""The stop guard: the interlock's own test, applied to a command before it leaves.

The supervisor (:mod:`gravcomp.mpc.supervisor`) stops the rig at sample j when a stop issued at
j + 1 could take a margin below its floor: its bound depends on where the axes are at j and how
fast they move, ``(y_j, v_j)``. Those are made by the commands sent D = τ / T periods before, so a
command that drives axes toward each other faster than the margin left lets them brake makes the
stop inevitable D periods later, whatever is sent after it. Tracking a reference that jumps, the
MPC did exactly that: the units chased the step at the drives' speed, the margins' bound fell
below the floor and the rig was stopped though its margins were still 175 mm.

The guard judges each command ``u_k`` (plus the controller's input-bias estimate: where the axes
will really be) as the supervisor will judge the position it makes: the axes at ``y = u_k``
moving at ``v = (u_k − u_{k−1}) / T`` at sample ``k + D``. The supervisor's bound
(:meth:`gravcomp.mpc.supervisor.Supervisor.worst_margins`: the same limits, the sensors' noise and
resolution allowed for as it does; the lag its prior, or the delay the controller has learnt, not
the lag the supervisor learns) must be at least ``floor + GUARD_MARGIN_M``. Where it is not, the
axes of the margins that fail are braked, each axis's increment reduced toward zero by its
acceleration limit less the drives' reserve,

    Δu_k = sign(Δu_{k−1}) · max(|Δu_{k−1}| − (1 − r) a T², 0),   u_k = clip(u_{k−1} + Δu_k),

the other axes as commanded, and that command is sent when its bound is the higher and none of its
margins at ``k + D`` is lower than the command's where that one is below zero. A unit the
brake would leave more than :data:`GUARD_TRACKING_M` from its reference, and further from it than
it already is, keeps its command: braking trades time, not the arm's support. On an infeasible
reference that the arm really follows, braking the rig alone would leave the arm behind (a
crossing the rig cannot avoid: 213 mm of tracking error without this rule, 11 mm with it); there
the command goes and the supervisor stops the rig and the arm together. (Budgeting the brakes'
own share of the error instead let that crossing run to 213 mm: a brake's deficit in speed
outlives it, the controller's next commands accelerating from the braked speed.) One period of
braking before a stop moves the whole range of an axis's stops back against its motion, by about
``2 a T L`` (L the lag): the margins the axis was closing gain that, those it was opening lose it,
which is why the guard compares the two bounds rather than trusting the brake. The supervisor is
still the guarantee: the guard is a model of it, judged on commands, not on the positions the
interlock measures.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from gravcomp.mpc.interface import clip
from gravcomp.mpc.supervisor import Supervisor, least
from gravcomp.pipeline.axes import AxisArrays, UnitLayout, tracked
from gravcomp.pipeline.campaign import WHOLE_PERIODS_TOL, Rig, SupervisorSettings

GUARD_TRACKING_M = 0.01
"""The brake may leave a unit at most this far from its reference [m] (x and z each), or no further
than it already is: braking trades time, not the arm's support. A rig that brakes while the arm
moves on leaves its cables slanted (a 500 N cable 2 m long pushes the arm sideways by 2.5 N per
10 mm); where only more would keep the margins, the command goes and the supervisor stops the
rig and the arm together."""

GUARD_MARGIN_M = 2e-3
"""The guard keeps each margin's bound this far above the supervisor's floor [m]: what the rig's
true positions may differ from its commands plus the input bias (the tracking error, 1.6 mm at
most over the 200 runs of the wide box); the sensors' allowance is the supervisor's own."""


class StopGuard:
    """The guard (module docstring).

    Args: rig; settings: ``[supervisor]`` (its floor and lag prior); f: (K, N−1) the reference's
    boundaries of the pairs [m]; layout: the units; reserve: the share of each axis's acceleration
    the brake command leaves to the drives [-]; sensor_noise_m, sensor_resolution_m: the interlock
    sensors' (the supervisor's allowance for them, in position and speed) [m].
    """

    def __init__(self, rig: Rig, settings: SupervisorSettings, f: np.ndarray, layout: UnitLayout,
                 reserve: float = 0.0, sensor_noise_m: float = 0.0, sensor_resolution_m: float = 0.0) -> None:
        self.T = rig.period_s
        self.delay_steps = rig.delay_steps
        self.floor_m = settings.floor_m + GUARD_MARGIN_M
        self.prior_s = settings.delay_max_s
        # the supervisor's bound, judged against the guard's floor (its crude bound is taken where
        # that clears it)
        settings = dataclasses.replace(settings, floor_m=self.floor_m)
        lim = AxisArrays.of(rig, layout)
        self.lower, self.upper = lim.lower, lim.upper
        self.layout = layout
        self.f = np.asarray(f, dtype=float).reshape(-1, layout.n_units - 1)
        self.xa, self.xb, self.za = layout.xa, layout.xb, layout.za
        self.decel = (1.0 - reserve) * lim.accel * self.T**2          # [m/period²]
        self.bound = Supervisor(rig, settings, f, np.zeros(layout.n_axes), sensor_noise_m, sensor_resolution_m,
                                layout)
        self.last = len(self.bound.f) - 1

    def lag_s(self, extra_periods: float = 0.0) -> float:
        """The lag the bound uses [s]: the supervisor's prior, or the rig's delay plus the periods it
        has shown itself later than the model (whole periods, as the supervisor counts them)."""
        lag = max(self.prior_s, self.T * (self.delay_steps + extra_periods), self.T)
        return self.T * math.ceil(lag / self.T - WHOLE_PERIODS_TOL)

    def worst(self, k: int, command: np.ndarray, last: np.ndarray, lag_s: float) -> float:
        """The least margin bound [m] the supervisor will find at ``k + D`` with the axes at
        ``command`` (3N,) [m], moved from ``last`` (3N,) [m] in the period before."""
        j = min(k + self.delay_steps, self.last)
        return float(self.bound.worst_margins(command, (command - last) / self.T, j, lag_s).min())

    def brake(self, last: np.ndarray, last_increment: np.ndarray) -> np.ndarray:
        """(3N,) the brake command [m]: every axis's increment toward zero by its deceleration."""
        du = np.sign(last_increment) * np.maximum(np.abs(last_increment) - self.decel, 0.0)
        return clip(last + du, self.lower, self.upper)

    def clears(self, k: int, command: np.ndarray, last: np.ndarray, extra_periods: float = 0.0) -> bool:
        """Whether ``command`` (3N,) [m], moved from ``last`` (3N,) [m], leaves the supervisor's
        crude bound at ``k + D`` at or above the floor: :meth:`guard` would then let it go (its first
        test, compiled; the step asks it first and calls :meth:`guard`, building its other inputs,
        only where it fails)."""
        j = min(k + self.delay_steps, self.last)
        return bool(self.bound.crude_lowest(command, last, j, self.lag_s(extra_periods)) >= self.floor_m)

    def guard(self, k: int, command: np.ndarray, last: np.ndarray, last_increment: np.ndarray,
              extra_periods: float = 0.0, target: np.ndarray | None = None,
              last_target: np.ndarray | None = None) -> np.ndarray | None:
        """``command`` with the axes of its failing margins braked, when it would leave the
        supervisor a bound below the floor and the braked one leaves a higher bound (module
        docstring: units the brake would leave behind their reference keep their command); None
        when ``command`` may go. ``last`` (3N,) the command sent at k − 1, ``last_increment`` (3N,) its
        increment [m]; ``target``, ``last_target`` (2N,) the units' reference ``[X1, Z1, …]`` where
        this command and the last take effect [m] (None: tracking is not checked)."""
        lag = self.lag_s(extra_periods)
        j = min(k + self.delay_steps, self.last)
        margins = self.bound.worst_margins(command, (command - last) / self.T, j, lag)
        wanted = float(least(margins)[1])     # margins.min(), NaN when any is
        if wanted >= self.floor_m:
            return None
        # brake the axes of the margins whose bound fails, the rest as commanded
        involved = np.any(self.bound.M[margins < self.floor_m] != 0.0, axis=0)
        braked = np.where(involved, self.brake(last, last_increment), command)
        if target is not None and last_target is not None:
            # a unit the brake would leave beyond the budget from its reference, and further from it
            # than it already is, keeps its command
            behind = np.abs(tracked(braked) - target).reshape(-1, 2).max(axis=1)
            already = np.abs(tracked(last) - last_target).reshape(-1, 2).max(axis=1)
            for u in np.flatnonzero(behind > np.maximum(GUARD_TRACKING_M, already)):
                axes = [self.xa[u], self.xb[u], self.za[u]]
                braked[axes] = command[axes]
        if np.array_equal(braked, command) or not self.worst(k, braked, last, lag) > wanted:
            return None
        # never a margin at k + D lower than the command's, where that one is below zero (the safety
        # layer had ruled it out): braking takes room from the margins an axis was opening
        now_braked, now_wanted = self.margins_at(j, braked).min(), self.margins_at(j, command).min()
        if now_braked < min(0.0, now_wanted):
            return None
        return braked

    def margins_at(self, j: int, positions: np.ndarray) -> np.ndarray:
        """(3N−5,) the margins [m] of the axes at ``positions`` (3N,) [m] at sample ``j``."""
        return self.layout.margins(positions[self.xa], positions[self.xb], self.f[j])
