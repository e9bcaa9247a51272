"""The plant: pure delay, servo lag, saturation, quantisation and seeded noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gravcomp.mpc.plant import Plant
from gravcomp.pipeline.campaign import PlantSettings

OFF = PlantSettings(servo_lag_s=0.0, saturate=False, encoder_resolution_m=0.0, noise_std_m=0.0)


@pytest.mark.parametrize("delay_steps", [1, 2, 3])
def test_pure_delay(campaign, delay_steps: int) -> None:
    rng = np.random.default_rng(0)
    plant = Plant(campaign.rig, OFF, delay_steps * campaign.rig.period_s, np.zeros(9))
    commands = rng.uniform(-0.01, 0.01, (20, 9))
    seen = [plant.step(c).positions_m for c in commands]
    for k in range(delay_steps - 1, 20):
        np.testing.assert_array_equal(seen[k], commands[k - delay_steps + 1])
    for k in range(delay_steps - 1):
        np.testing.assert_array_equal(seen[k], 0.0)


def test_servo_lag_is_first_order(campaign) -> None:
    lag = 0.02
    plant = Plant(campaign.rig, PlantSettings(servo_lag_s=lag, saturate=False, encoder_resolution_m=0.0,
                                              noise_std_m=0.0), 0.01, np.zeros(9))
    target = np.full(9, 1e-3)
    for k in range(1, 6):
        y = plant.step(target).positions_m
        np.testing.assert_allclose(y, 1e-3 * (1 - math.exp(-k * 0.01 / lag)), rtol=1e-12)


def test_speed_and_acceleration_saturate(campaign) -> None:
    rig = campaign.rig
    plant = Plant(rig, PlantSettings(servo_lag_s=0.0, saturate=True, encoder_resolution_m=0.0, noise_std_m=0.0),
                  0.01, np.zeros(9))
    far = np.full(9, 5.0)
    ys = np.array([plant.step(far).positions_m for _ in range(200)])
    v = np.diff(np.vstack([np.zeros(9), ys]), axis=0) / rig.period_s
    a = np.diff(np.vstack([np.zeros(9), v]), axis=0) / rig.period_s
    assert v[:, 0].max() == pytest.approx(rig.beam.speed_max_m_s)
    assert np.abs(a[:, 0]).max() <= rig.beam.accel_max_m_s2 * (1 + 1e-9)
    assert np.abs(v[:, 1]).max() <= rig.winch.speed_max_m_s * (1 + 1e-9)
    assert ys[:, 1].max() <= rig.winch.travel_max_m  # the winch stops at its travel


def test_noise_is_seeded_and_quantised(campaign) -> None:
    settings = PlantSettings(servo_lag_s=0.0, saturate=False, encoder_resolution_m=1e-6, noise_std_m=5e-6, seed=7)
    a = Plant(campaign.rig, settings, 0.01, np.zeros(9))
    b = Plant(campaign.rig, settings, 0.01, np.zeros(9))
    ya = np.array([a.step(np.zeros(9)).positions_m for _ in range(2000)])
    yb = np.array([b.step(np.zeros(9)).positions_m for _ in range(2000)])
    np.testing.assert_array_equal(ya, yb)
    np.testing.assert_allclose(ya / 1e-6, np.round(ya / 1e-6), atol=1e-6)
    assert ya.std() == pytest.approx(5e-6, rel=0.05)
    np.testing.assert_array_equal(a.position, 0.0)  # noise is on the measurement, not the axis


@pytest.mark.parametrize("noise_std_m, resolution_m", [(2e-6, 1e-6), (2e-6, 0.0), (0.0, 1e-6), (0.0, 0.0)])
def test_the_readings_are_numpys_draw_per_period_to_the_bit(campaign, noise_std_m: float,
                                                            resolution_m: float) -> None:
    """The plant draws its sensors' noise in blocks and reads them compiled; every reading of both
    sensors is, to the bit, numpy's ``round(y + normal(0, σ s, n), r)`` with one draw per period from
    each sensor's own generator (the seed's, and ``[seed, 1]`` for the interlock): across block
    edges, with the noise scaled by a fault (``s`` 3, then 0) and without noise or quantisation."""
    from gravcomp.mpc.plant import NOISE_BLOCK_PERIODS, Health

    settings = PlantSettings(servo_lag_s=0.0, saturate=False, encoder_resolution_m=resolution_m,
                             noise_std_m=noise_std_m, seed=11)
    plant = Plant(campaign.rig, settings, 0.01, np.zeros(9))
    controller_rng, interlock_rng = np.random.default_rng(11), np.random.default_rng([11, 1])

    def expected(y: np.ndarray, rng: np.random.Generator, scale: float) -> np.ndarray:
        if noise_std_m > 0:
            y = y + rng.normal(0.0, noise_std_m * scale, 9)
        return np.round(y / resolution_m) * resolution_m if resolution_m > 0 else y

    np.testing.assert_array_equal(plant.measure().positions_m, expected(plant.position, controller_rng, 1.0))
    moves = np.random.default_rng(3).uniform(-0.05, 0.05, (2 * NOISE_BLOCK_PERIODS + 5, 9))
    for k, command in enumerate(moves):
        scale = 3.0 if 700 <= k < 1100 else 0.0 if 1500 <= k < 1600 else 1.0
        plant.set_health(Health(noise_scale=scale))
        np.testing.assert_array_equal(plant.interlock().positions_m, expected(plant.position, interlock_rng, scale),
                                      err_msg=f"interlock, period {k}")
        reading = plant.step(command).positions_m
        np.testing.assert_array_equal(reading, expected(plant.position, controller_rng, scale),
                                      err_msg=f"controller, period {k}")
