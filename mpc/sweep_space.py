"""What a sweep may vary (:mod:`gravcomp.mpc.sweep`): each parameter of the plant and of the arm,
its unit and the nominal box of a realistic rig, the default range of ``--vary`` (kept apart from
the sweep's engines and reports, so that every command's options can name them without importing
those).
"""

from __future__ import annotations

from dataclasses import dataclass

from gravcomp.pipeline.errors import InputError


@dataclass(frozen=True)
class Parameter:
    """One sweepable parameter: its unit and its nominal range (the default box)."""

    name: str
    unit: str
    low: float
    high: float
    what: str
    signed: bool = False
    """The range may be negative (an early arm, a slow one)."""


PARAMETERS: dict[str, Parameter] = {p.name: p for p in (
    Parameter("delay_s", "s", 0.005, 0.02, "the plant's transport delay (0.5–2 T of the default rig)"),
    Parameter("servo_lag_s", "s", 0.0, 0.005, "the axes' first-order servo lag"),
    Parameter("gain", "-", 0.95, 1.05, "per-axis gain on commanded increments, each axis in 1 ± |g − 1|"),
    Parameter("noise_std_m", "m", 0.0, 1e-5, "measurement noise, standard deviation"),
    Parameter("encoder_resolution_m", "m", 1e-7, 1e-6, "encoder quantisation"),
    Parameter("arm_speed_error", "-", -0.01, 0.01, "the arm runs at 1 + this of its planned timing", signed=True),
    Parameter("arm_start_delay_s", "s", -0.2, 0.2, "the arm starts this late (negative: early)", signed=True),
    Parameter("arm_path_offset_m", "m", 0.0, 0.005, "size of the interfaces' offset (its direction from the seed)"),
    Parameter("measurement_noise_m", "m", 0.0, 1e-4, "the interfaces' measurement noise, standard deviation"),
    Parameter("measurement_latency_s", "s", 0.0, 0.01, "the interfaces' measurement latency"),
)}
"""The plant's and the arm's parameters a sweep varies, with the nominal box as their default range."""

ARM_KEYS: dict[str, str] = {"arm_speed_error": "speed_error", "arm_start_delay_s": "start_delay_s",
                            "measurement_noise_m": "measurement_noise_m",
                            "measurement_latency_s": "measurement_latency_s"}
"""The arm's parameters by their ``[arm]`` key (``arm_path_offset_m`` is a size, drawn into x and z)."""


def default_vary() -> tuple[tuple[str, float, float], ...]:
    """Every plant parameter over its nominal range."""
    return tuple((p.name, p.low, p.high) for p in PARAMETERS.values())


def parse_vary(text: str) -> tuple[str, float, float]:
    """``NAME=LO:HI`` → ``(name, lo, hi)``; InputError naming the option otherwise."""
    name, _, rng = text.partition("=")
    lo, _, hi = rng.partition(":")
    try:
        return name.strip(), float(lo), float(hi)
    except ValueError:
        raise InputError("command line", f"--vary {text}", "NAME=LO:HI with numbers LO and HI") from None
