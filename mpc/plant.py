"""A realistic model of the rig's nine axes: ``measurement = plant.step(command)``.

Each axis (beams ``xa``, winches ``xb``, sliders ``za`` of units 1, 3, 5) has

- a transport delay (default τ, a whole number ≥ 1 of periods): a command issued at sample k is
  the axis's position at sample k + delay (without lag);
- an optional first-order servo lag (time constant ``servo_lag_s``), integrated exactly per period;
- speed and acceleration saturation at the axis's limits, and hard travel stops;
- encoder quantisation of the measured position (``encoder_resolution_m``);
- seeded Gaussian measurement noise (``noise_std_m``).

Defaults (campaign ``[plant]``) and why they are realistic for a large gantry rig: a delay of one
10 ms period (the paper's τ: bus cycle plus drive update); a 2 ms servo lag (a position loop of
about 80 Hz bandwidth with velocity feed-forward); saturation at the campaign's axis limits (the
drives enforce them); 1 µm encoder resolution and 2 µm noise (linear scales on metre-class axes).
With every imperfection off the plant is a pure delay.
"""

from __future__ import annotations

import math

import numpy as np

from mpc.interface import AxisArrays, Measurement
from pipeline.campaign import Campaign, PlantSettings, Rig


class Plant:
    """The simulated rig.

    Args:
        rig: the rig (period, limits). settings: the imperfections. delay_s: the axes' delay [s].
        initial_m: (9,) initial axis positions [m] (at rest).
    """

    def __init__(self, rig: Rig, settings: PlantSettings, delay_s: float, initial_m: np.ndarray) -> None:
        self.T = rig.period_s
        self.settings = settings
        self.limits = AxisArrays.of(rig)
        self.delay_steps = round(delay_s / self.T)
        self.position = np.asarray(initial_m, dtype=float).copy()
        self.velocity = np.zeros(9)
        if self.delay_steps < 1:
            raise ValueError("the plant's delay must be at least one period")
        # commands on their way: the one issued at k reaches the axis at sample k + delay
        self.queue = [self.position.copy() for _ in range(self.delay_steps - 1)]
        self.alpha = 1.0 - math.exp(-self.T / settings.servo_lag_s) if settings.servo_lag_s > 0 else 1.0
        self.rng = np.random.default_rng(settings.seed)
        self.t_s = 0.0
        self.k = 0
        self.stuck: np.ndarray | None = None       # per-axis mask: the axis ignores commands (faults)
        self.speed_scale = np.ones(9)               # per-axis fraction of the speed limit (faults)
        self.noise_scale = 1.0                      # multiplies noise_std_m (faults)

    def set_delay_steps(self, steps: int) -> None:
        """Change the axes' delay (a fault): a longer one holds the oldest command in flight, a
        shorter one drops the oldest."""
        steps = max(1, int(steps))
        while len(self.queue) < steps - 1:
            self.queue.insert(0, self.queue[0].copy() if self.queue else self.position.copy())
        del self.queue[: len(self.queue) - (steps - 1)]
        self.delay_steps = steps

    @classmethod
    def for_campaign(cls, campaign: Campaign, initial_m: np.ndarray) -> Plant:
        return cls(campaign.rig, campaign.plant, campaign.plant_delay_s, initial_m)

    def measure(self) -> Measurement:
        """The current measurement: true positions plus noise, quantised."""
        s = self.settings
        y = self.position
        if s.noise_std_m > 0:
            y = y + self.rng.normal(0.0, s.noise_std_m * self.noise_scale, 9)
        if s.encoder_resolution_m > 0:
            y = np.round(y / s.encoder_resolution_m) * s.encoder_resolution_m
        return Measurement(t_s=self.t_s, positions_m=y)

    def step(self, command: np.ndarray) -> Measurement:
        """Apply a command (9,) [m], advance one period, return the next measurement."""
        command = np.asarray(command, dtype=float)
        self.queue.append(command.copy())
        target = self.queue.pop(0)
        if self.stuck is not None:
            target = np.where(self.stuck, self.position, target)
        new = target.copy() if self.alpha == 1.0 else self.position + self.alpha * (target - self.position)
        if self.settings.saturate:
            T = self.T
            lim = self.limits
            v = (new - self.position) / T
            vmax = lim.speed * self.speed_scale
            v = np.clip(v, np.maximum(-vmax, self.velocity - lim.accel * T),
                        np.minimum(vmax, self.velocity + lim.accel * T))
            new = self.position + v * T
        new = np.clip(new, self.limits.lower, self.limits.upper)
        self.velocity = (new - self.position) / self.T
        self.position = new
        self.k += 1
        self.t_s = self.k * self.T
        return self.measure()
