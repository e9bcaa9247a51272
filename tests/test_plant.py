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
