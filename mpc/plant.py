"""A realistic model of the rig's axes (nine for three units, 3n for n): ``measurement = plant.step(command)``.

Each axis (beams ``xa``, winches ``xb``, sliders ``za`` of every unit) has

- a transport delay ``D`` [s], any value: the command issued at sample k is the drive's setpoint
  for time ``kT + D``, and the drive interpolates linearly between setpoints, so with
  ``D = (m + φ) T`` (m ≥ 1 whole, 0 ≤ φ < 1) the setpoint at sample j + 1 is
  ``s_{j+1} = (1 − φ) c_{j+1−m} + φ c_{j−m}``. A delay below one period acts as one period: the
  sampled loop cannot act before the next sample;
- a gain ``g`` on commanded increments (``[plant] gain``, default 1): the axis's target moves by
  ``g (s_{j+1} − s_j)`` per period, within the travel, so a gain error makes the axis drift from
  its commands until the controller's feedback pulls it back;
- an optional first-order servo lag (time constant ``servo_lag_s``), integrated exactly per period;
- speed and acceleration saturation at the axis's limits (the interlock's guarantee needs it on:
  the supervisor's braking distances count on the acceleration limit), closing a gap to its
  target no faster than it can brake for it (a drive that only clipped its acceleration would
  overshoot a step and ring), and hard travel stops;
- encoder quantisation of the measured position (``encoder_resolution_m``);
- seeded Gaussian measurement noise (``noise_std_m``);
- a protective stop (:meth:`Plant.brake`, the interlock's stop): it reaches the drives over the
  same transport path (after ``D``), until then the setpoints in flight are executed; from then on
  every axis decelerates at its acceleration limit to rest, ignoring commands (a drive-level
  ramp-down, as a safe stop 1 does).

The interlock sensors (:meth:`Plant.interlock`) read the same axes with their own noise, so a
controller-side dropout does not blank them.

Defaults (campaign ``[plant]``) and why they are realistic for a large gantry rig: a delay of one
10 ms period (the paper's τ: bus cycle plus drive update); a 2 ms servo lag (a position loop of
about 80 Hz bandwidth with velocity feed-forward); saturation at the campaign's axis limits (the
drives enforce them); 1 µm encoder resolution and 2 µm noise (linear scales on metre-class axes).
With every imperfection off the plant is a pure delay.

Faults change the plant's state of health through :meth:`Plant.set_health` and
:meth:`Plant.set_delay` only (:class:`gravcomp.mpc.faults.FaultyPlant`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from gravcomp.mpc.interface import Measurement, clip
from gravcomp.pipeline.axes import THREE_UNITS, AxisArrays, UnitLayout
from gravcomp.pipeline.campaign import WHOLE_PERIODS_TOL, Campaign, PlantSettings, Rig

BRAKING_GAP_PERIODS = 10.0
"""A drive brakes for its target when it trails it by more than this many periods' acceleration
(``a T²``, 1 mm on the default rig) [-]: a large gap (a released stuck axis, a command that
jumped) is closed without overshoot; the sub-millimetre lag of normal tracking is left to the
acceleration limit alone."""


NOISE_BLOCK_PERIODS = 1024
"""A sensor's noise is drawn this many periods at a time [-]: the same numbers in the same order as
one draw per period (one generator per sensor, read nowhere else), without a generator call each
period."""


class _Noise:
    """A sensor's standard normal draws, ``n`` a period (its axes), from its own generator."""

    def __init__(self, rng: np.random.Generator, n: int) -> None:
        self.rng = rng
        self.n = n
        self.block = np.empty((0, n))
        self.used = 0

    def draw(self) -> np.ndarray:
        """(n,) this period's draws [-] (the generator's next n standard normals)."""
        if self.used == len(self.block):
            self.block = self.rng.standard_normal((NOISE_BLOCK_PERIODS, self.n))
            self.used = 0
        self.used += 1
        return self.block[self.used - 1]


@dataclass(frozen=True)
class Health:
    """The plant's state of health for one period (what faults change).

    Attributes:
        noise_scale: multiplies ``noise_std_m`` [-]. stuck: (3n,) the axes that ignore their
            commands (None: none). speed_scale: (3n,) fraction of each axis's speed limit [-]
            (None: every axis at its full limit).
    """

    noise_scale: float = 1.0
    stuck: np.ndarray | None = None
    speed_scale: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise_scale) and self.noise_scale >= 0.0):
            raise ValueError(f"noise_scale must be finite and ≥ 0, got {self.noise_scale}")


NOMINAL = Health()
"""Every axis healthy."""


class Plant:
    """The simulated rig.

    Args:
        rig: the rig (period, limits). settings: the imperfections. delay_s: the axes' delay [s]
            (≥ 0; below one period it acts as one period).
        initial_m: (3n,) initial axis positions [m] (at rest). layout: the n units.
    """

    def __init__(self, rig: Rig, settings: PlantSettings, delay_s: float, initial_m: np.ndarray,
                 layout: UnitLayout = THREE_UNITS) -> None:
        self.T = rig.period_s
        self.settings = settings
        self.n_axes = na = layout.n_axes
        self.limits = AxisArrays.of(rig, layout)
        self.position = np.asarray(initial_m, dtype=float).reshape(na).copy()
        self.velocity = np.zeros(na)
        self.gain = np.broadcast_to(np.asarray(settings.gain, dtype=float), (na,)).copy()
        self.unit_gain = bool(np.all(self.gain == 1.0))
        self.sent = [self.position.copy()]          # the commands in flight, newest last
        self.setpoint = self.position.copy()         # the interpolated setpoint s_j
        self.target = self.position.copy()           # the gain-affected target r_j
        self.last_target = self.position.copy()      # the target the axis headed for last period
        self.set_delay(delay_s)
        self.alpha = 1.0 - math.exp(-self.T / settings.servo_lag_s) if settings.servo_lag_s > 0 else 1.0
        self.noise = _Noise(np.random.default_rng(settings.seed), na)
        self.interlock_noise = _Noise(np.random.default_rng([settings.seed, 1]), na)
        self._quiet = np.zeros(na)                   # the draws of a sensor without noise
        self.t_s = 0.0
        self.k = 0
        self.brake_from: int | None = None           # the first sample the brake acts on
        self._free = np.zeros(na, dtype=bool)        # no axis stuck
        self.set_health(NOMINAL)

    def set_health(self, health: Health) -> None:
        """The state of health from this period on (faults)."""
        self.noise_scale = health.noise_scale
        self.stuck = health.stuck
        self.speed_scale = np.ones(self.n_axes) if health.speed_scale is None else health.speed_scale

    @property
    def true_positions(self) -> np.ndarray:
        """(3n,) the axes' true positions now [m]."""
        return self.position

    def set_delay(self, delay_s: float) -> None:
        """Set the axes' delay [s] (also a fault): a longer one holds the oldest command in
        flight, a shorter one drops the oldest."""
        periods = max(float(delay_s) / self.T, 1.0)
        self.delay_s = periods * self.T
        self.m = math.floor(periods + WHOLE_PERIODS_TOL)
        self.phi = max(0.0, periods - self.m)
        while len(self.sent) < self.m + 1:
            self.sent.insert(0, self.sent[0].copy())

    @classmethod
    def for_campaign(cls, campaign: Campaign, initial_m: np.ndarray) -> Plant:
        return cls(campaign.rig, campaign.plant, campaign.plant_delay_s, initial_m, campaign.layout)

    def _sensed(self, noise: _Noise) -> np.ndarray:
        s = self.settings
        noisy = s.noise_std_m > 0
        return _reading(self.position, noise.draw() if noisy else self._quiet, noisy,
                        float(s.noise_std_m * self.noise_scale), float(s.encoder_resolution_m))

    def measure(self) -> Measurement:
        """The controller's measurement: true positions plus noise, quantised."""
        return Measurement(k=self.k, t_s=self.t_s, positions_m=self._sensed(self.noise))

    def interlock(self) -> Measurement:
        """The interlock sensors' measurement: the same axes, their own noise."""
        return Measurement(k=self.k, t_s=self.t_s, positions_m=self._sensed(self.interlock_noise))

    def brake(self) -> None:
        """Start a protective stop now: from ``D`` later every axis brakes at its acceleration
        limit to rest; commands are ignored from now on."""
        if self.brake_from is None:
            self.brake_from = self.k + math.ceil(self.delay_s / self.T - WHOLE_PERIODS_TOL)

    @property
    def braking(self) -> bool:
        return self.brake_from is not None

    @property
    def at_rest(self) -> bool:
        """A stop was issued and every axis has come to rest."""
        return self.brake_from is not None and self.k >= self.brake_from and not np.any(self.velocity)

    def step(self, command: np.ndarray) -> Measurement:
        """Apply a command (3n,) [m] (ignored once a stop was issued), advance one period, return
        the next measurement."""
        T = self.T
        lim = self.limits
        if self.brake_from is None:
            self.sent.append(np.asarray(command, dtype=float).copy())
        else:
            self.sent.append(self.sent[-1])
        del self.sent[: len(self.sent) - (self.m + 1)]
        if self.brake_from is not None and self.k + 1 >= self.brake_from:   # braking at the limit
            dv = np.minimum(np.abs(self.velocity), lim.accel * T)
            new = self.position + (self.velocity - np.sign(self.velocity) * dv) * T
            clipped = clip(new, lim.lower, lim.upper)
            self.velocity = (clipped - self.position) / T
            self.velocity[clipped != new] = 0.0       # an axis on its hard stop is at rest
            self.position = clipped
        else:
            stuck = self._free if self.stuck is None else self.stuck
            self.position, self.velocity = _drive(
                self.sent[-self.m], self.sent[-self.m - 1], self.phi, self.setpoint, self.target, self.last_target,
                self.position, self.velocity, self.gain, self.unit_gain, stuck, self.alpha, self.settings.saturate,
                lim.lower, lim.upper, lim.accel, lim.speed, self.speed_scale, T, self.brake_from is not None)
        self.k += 1
        self.t_s = self.k * T
        return self.measure()


@njit(cache=True)
def _reading(position: np.ndarray, draws: np.ndarray, noisy: bool, std_m: float, resolution_m: float) -> np.ndarray:
    """(3n,) a sensor's reading [m] of the axes at ``position`` (3n,) [m]: plus ``std_m`` [m] times
    its standard normal ``draws`` (3n,) when ``noisy``, quantised to ``resolution_m`` [m] when
    positive (compiled, numba: numpy's ``normal`` is ``0 + std · z`` and ``np.round`` is
    ``rint(y / r) · r``, the same sums, so the same readings to the bit)."""
    out = np.empty(position.shape[0])
    for j in range(position.shape[0]):
        y = position[j] + (0.0 + std_m * draws[j]) if noisy else position[j]
        out[j] = np.rint(y / resolution_m) * resolution_m if resolution_m > 0 else y
    return out


@njit(cache=True, error_model="numpy")
def _drive(sent_m: np.ndarray, sent_m1: np.ndarray, phi: float, setpoint: np.ndarray, target: np.ndarray,
           last_target: np.ndarray, position: np.ndarray, velocity: np.ndarray, gain: np.ndarray, unit_gain: bool,
           stuck: np.ndarray, alpha: float, saturate: bool, lower: np.ndarray, upper: np.ndarray,
           accel: np.ndarray, speed: np.ndarray, speed_scale: np.ndarray, T: float,
           stop_issued: bool) -> tuple[np.ndarray, np.ndarray]:
    """One period of every drive before a stop acts (compiled, numba; the module docstring's model, by
    the array version's sums axis by axis): the setpoint interpolated between the commands sent m
    and m + 1 periods ago (``sent_m``, ``sent_m1``, (3n,) [m]), the gain-affected target (within
    travel), the servo lag, the saturation and the hard stops. Updates ``setpoint``, ``target``
    and ``last_target`` (3n,) [m] in place; returns the new positions [m] and velocities [m/s]
    (new arrays: a measurement may hold the old ones). ``stop_issued``: a protective stop was
    issued and has not yet reached the drives (an axis that meets its hard stop is then at rest)."""
    n = position.shape[0]
    new_position, new_velocity = np.empty(n), np.empty(n)
    for j in range(n):
        sp = (1.0 - phi) * sent_m[j] + phi * sent_m1[j]
        # a drive holds no target beyond its travel (a gain error's would wind up on the hard stop)
        tgt = sp if unit_gain else min(max(target[j] + gain[j] * (sp - setpoint[j]), lower[j]), upper[j])
        target[j], setpoint[j] = tgt, sp
        aim = position[j] if stuck[j] else tgt
        new = aim if alpha == 1.0 else position[j] + alpha * (aim - position[j])
        if saturate:
            v = (new - position[j]) / T
            # the drive closes a gap to its moving target no faster than it can brake for it
            # (a position loop with an acceleration limit that did not would overshoot and ring)
            moved = (aim - last_target[j]) / T
            gap = last_target[j] - position[j]      # beyond the target's own motion
            a = accel[j]
            approach = math.sqrt(0.25 * (a * T) ** 2 + 2.0 * a * abs(gap)) - 0.5 * a * T   # braking_speed(gap, a, T)
            if abs(gap) > BRAKING_GAP_PERIODS * a * T**2:       # tracking within it is the position loop's
                if gap > 0:
                    v = min(v, moved + approach)
                elif gap < 0:
                    v = max(v, moved - approach)
            # a lowered speed limit (a fault) is reached at the acceleration limit, not at once
            vmax = max(speed[j] * speed_scale[j], abs(velocity[j]) - a * T)
            v = min(max(v, max(-vmax, velocity[j] - a * T)), min(vmax, velocity[j] + a * T))
            new = position[j] + v * T
        last_target[j] = aim
        clipped = min(max(new, lower[j]), upper[j])
        new_velocity[j] = 0.0 if stop_issued and clipped != new else (clipped - position[j]) / T
        new_position[j] = clipped
    return new_position, new_velocity
