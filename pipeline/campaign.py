"""The campaign file: what to test, on which arm, under which rig, with which settings.

A campaign is a TOML file whose keys carry their units (``_m``, ``_s``, ``_rad``, ``_m_s``,
``_m_s2``); paths are relative to the file. :func:`load_campaign` validates every key and returns a
frozen :class:`Campaign`; any problem is an :class:`~gravcomp.pipeline.errors.InputError` naming the file, the
key and what was expected. The embedded default campaign (Table 2 of the seed paper on the default
7-DOF arm) is found by :func:`default_campaign_path`.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import re
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gravcomp.pipeline.axes import AXIS_NAMES, UNITS, UnitLayout
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.files import check_file, sha256_file

TIMING_MODES: tuple[str, ...] = ("keyframes", "toppra")

CAMPAIGN_MAX_BYTES = 1024**2
"""Largest campaign file read [bytes]."""

WHOLE_PERIODS_TOL = 1e-9
"""Relative tolerance [-] when checking that the delay is a whole number of periods."""


def default_campaign_path() -> Path:
    """Path of the embedded default campaign (``examples/table2/campaign.toml``).

    The same relative path from this module in the wheel (``gravcomp/examples``, package data)
    and in the source tree of an editable install (``examples/`` beside ``pipeline/``).
    """
    candidate = Path(__file__).resolve().parent.parent / "examples" / "table2" / "campaign.toml"
    if candidate.is_file():
        return candidate
    raise InputError(candidate, "", "the embedded default campaign is missing from this install")


# --------------------------------------------------------------------------- parameter types


def _require(ok: bool, where: str, expected: str) -> None:
    if not ok:
        raise InputError("campaign", where, expected)


RIG_SIZE_MAX_M = 100.0
"""The largest length or position of the rig or the arm's mount accepted [m]: a rig fits a hall, and
a number beyond this is millimetres written for metres (``slider_travel_m = 700``)."""

ANGLE_MAX_RAD = 2.0 * math.pi
"""The largest mount angle accepted [rad]: beyond a turn it is degrees written for radians
(``yaw_rad = 20``)."""


def _length(value: float, key: str) -> None:
    _require(abs(value) <= RIG_SIZE_MAX_M, key, _length_expected(value))


def _length_expected(value: float) -> str:
    return f"a length of at most {RIG_SIZE_MAX_M:g} m in metres, got {value:g} (millimetres?)"


@dataclass(frozen=True)
class AxisLimits:
    """Travel, speed and acceleration limits of one kind of rig axis.

    Attributes:
        travel_min_m, travel_max_m: position range [m] (beams and sliders in frame A, winch
            offsets along their slider).
        speed_max_m_s: speed limit [m/s], > 0.
        accel_max_m_s2: acceleration limit [m/s²], > 0.
    """

    travel_min_m: float
    travel_max_m: float
    speed_max_m_s: float
    accel_max_m_s2: float

    def __post_init__(self) -> None:
        _require(self.travel_min_m < self.travel_max_m, "travel_min_m",
                 f"less than travel_max_m ({self.travel_min_m} >= {self.travel_max_m})")
        _require(self.speed_max_m_s > 0, "speed_max_m_s", "a positive speed")
        _require(self.accel_max_m_s2 > 0, "accel_max_m_s2", "a positive acceleration")
        _length(self.travel_min_m, "travel_min_m")
        _length(self.travel_max_m, "travel_max_m")


@dataclass(frozen=True)
class Interface:
    """One suspension interface on the arm and the unit that carries it.

    Attributes:
        unit: the suspension unit's id, a positive integer (units are ordered left to right by id;
            the paper's rig has 1, 3 and 5).
        link: a URDF link name; the interface is at ``offset_m`` in that link's frame.
        offset_m: (3,) offset [m] in the link frame.
    """

    unit: int
    link: str
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _require(isinstance(self.unit, int) and self.unit >= 1, "unit", f"a positive integer id, got {self.unit}")
        _require(bool(self.link), "link", "a URDF link name")
        _require(len(self.offset_m) == 3, "offset_m", "three numbers [m]")
        for v in self.offset_m:
            _length(v, "offset_m")


@dataclass(frozen=True)
class Cables:
    """The winches' cables (``[rig.winch]``, with the axis limits of the winch units): each hangs
    vertically from its drum at ``height_m`` (y in frame A) [m] to its interface, and pulls within
    ``[tension_min_N, tension_max_N]`` [N] (taut to rated), changing by at most
    ``tension_rate_max_N_s`` [N/s]. The defaults describe a rig whose cables are rated well above
    the default arm's 1305 N (the plan's tensions there: 103–518 N, rates ≤ 28 N/s)."""

    tension_min_N: float = 20.0
    tension_max_N: float = 1500.0
    tension_rate_max_N_s: float = 500.0
    height_m: float = 3.0
    vertical_travel_max_m: float = 0.2
    """The most an interface may rise and fall over a campaign [m] before the reference warns: the
    rig follows x and z, the cable takes y (an arm mounted on its side moves by a metre)."""

    def __post_init__(self) -> None:
        _require(self.tension_min_N >= 0, "tension_min_N", "a tension ≥ 0 N")
        _require(self.tension_max_N > self.tension_min_N, "tension_max_N", "a tension above tension_min_N")
        _require(self.tension_rate_max_N_s > 0, "tension_rate_max_N_s", "a positive rate")
        _length(self.height_m, "height_m")
        _require(self.vertical_travel_max_m > 0, "vertical_travel_max_m", "a positive length")
        _length(self.vertical_travel_max_m, "vertical_travel_max_m")


UP_AXES = ("y", "z")
"""The URDF axes ``[mount] up_axis`` may name as the arm's up: frame A's (gravcomp's, y up) or ROS's
(every ROS and example-robot-data arm is z up)."""


def _rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Mount:
    """The arm base pose in frame A (y up) at the keyframes' zero base pose.

    At every instant the base pose in A is

        Trans(x_m + base_x, y_m, z_m + base_z) · RotY(yaw_rad + base_yaw) · RotZ(pitch_rad) · RotX(roll_rad) · U

    with ``U`` turning the URDF's ``up_axis`` onto A's +y: the identity for ``"y"``, ``RotX(−π/2)``
    for ``"z"`` (the URDF's +z up, its +x along A's +x, its +y along A's −z). Roll and pitch tilt
    the base about A's x and z before the yaw about the vertical; the base moves (keyframes'
    base_x, base_z, base_yaw) in A's horizontal plane. Angles [rad], within ±2π.
    """

    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    yaw_rad: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    up_axis: str = "y"

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m", "z_m"):
            _length(getattr(self, name), name)
        for name in ("yaw_rad", "roll_rad", "pitch_rad"):
            value = getattr(self, name)
            _require(abs(value) <= ANGLE_MAX_RAD, name, f"an angle in radians within ±2π, got {value:g} (degrees?)")
        _require(self.up_axis in UP_AXES, "up_axis", f"one of {', '.join(map(repr, UP_AXES))}, got {self.up_axis!r}")

    def fixed_rotation(self) -> np.ndarray:
        """(3, 3) ``RotZ(pitch_rad) · RotX(roll_rad) · U``: the URDF's base frame in the frame the
        base's yaw turns (class docstring)."""
        up = np.eye(3) if self.up_axis == "y" else _rot_x(-math.pi / 2)
        return _rot_z(self.pitch_rad) @ _rot_x(self.roll_rad) @ up


@dataclass(frozen=True)
class Rig:
    """The suspension rig (seed paper Table 3 and Section 4.3.3, in SI).

    Attributes:
        period_s: control period T [s].
        delay_s: axis transport delay τ [s], a whole number of periods.
        collision_distance_m: fundamental collision distance G [m].
        shape_factor: β of ``f(z, k) = G exp(-β k² z² / G²)`` [-]; ≤ 2.45 keeps f above the
            triangular boundary.
        avoid_speed_max_m_s: v_x,max, the beams' maximum separation speed [m/s].
        close_speed_min_m_s: lower clamp of the sliders' closing speed in ``k = v_x,max / v_close``
            [m/s] (the paper leaves k unbounded as v_close → 0; k is also clamped to ≥ 1).
        slider_travel_m: winch offset travel B along each slider, ±B [m].
        beam: X-axis bridge beams (global x). slider: Z-axis sliders (global z).
        winch: winch units along their sliders (travel ±slider_travel_m).
        gravity_m_s2: gravity, along −y of frame A [m/s²].
        cables: the winches' cables (tensions, drum height).
    """

    period_s: float
    delay_s: float
    collision_distance_m: float
    shape_factor: float
    avoid_speed_max_m_s: float
    close_speed_min_m_s: float
    slider_travel_m: float
    beam: AxisLimits
    slider: AxisLimits
    winch: AxisLimits
    gravity_m_s2: float = 9.81
    cables: Cables = field(default_factory=Cables)

    def __post_init__(self) -> None:
        _require(self.gravity_m_s2 > 0, "gravity_m_s2", "a positive acceleration")
        for name in ("period_s", "delay_s", "collision_distance_m", "shape_factor",
                     "avoid_speed_max_m_s", "close_speed_min_m_s", "slider_travel_m"):
            _require(getattr(self, name) > 0, name, "a positive number")
        _require(self.delay_s <= DELAY_MAX_S, "delay_s", f"a delay of at most {DELAY_MAX_S} s")
        for name in ("collision_distance_m", "slider_travel_m"):
            _length(getattr(self, name), name)
        _require(PERIOD_RANGE_S[0] <= self.period_s <= PERIOD_RANGE_S[1], "period_s",
                 f"a period in [{PERIOD_RANGE_S[0]}, {PERIOD_RANGE_S[1]}] s")
        ratio = self.delay_s / self.period_s
        _require(abs(ratio - round(ratio)) <= WHOLE_PERIODS_TOL * max(1.0, ratio),
                 "delay_s", f"a whole number of periods ({self.period_s} s), got {self.delay_s}")
        _require(self.winch.travel_min_m == -self.slider_travel_m
                 and self.winch.travel_max_m == self.slider_travel_m,
                 "winch", "travel of ±slider_travel_m")

    @property
    def delay_steps(self) -> int:
        """τ / T, the delay in whole periods."""
        return round(self.delay_s / self.period_s)


@dataclass(frozen=True)
class Timing:
    """How the keyframes are timed.

    Attributes:
        mode: ``"keyframes"`` (each segment its CSV duration, rest to rest, quintic blend) or
            ``"toppra"`` (time-optimal along a smooth path through the keyframes).
        joint_accel_max_rad_s2: joint acceleration limit for toppra [rad/s²] (URDFs carry none).
        base_speed_max_m_s, base_accel_max_m_s2: base translation limits for toppra, per axis.
        base_yaw_rate_max_rad_s, base_yaw_accel_max_rad_s2: base rotation limits for toppra.
        toppra_gridpoints: number of toppra gridpoints along the path.
    """

    mode: str = "keyframes"
    joint_accel_max_rad_s2: float = 0.1
    base_speed_max_m_s: float = 0.2
    base_accel_max_m_s2: float = 0.1
    base_yaw_rate_max_rad_s: float = 0.1
    base_yaw_accel_max_rad_s2: float = 0.1
    toppra_gridpoints: int = 4000

    def __post_init__(self) -> None:
        _require(self.mode in TIMING_MODES, "mode", f"one of {TIMING_MODES}, got {self.mode!r}")
        for name in ("joint_accel_max_rad_s2", "base_speed_max_m_s", "base_accel_max_m_s2",
                     "base_yaw_rate_max_rad_s", "base_yaw_accel_max_rad_s2"):
            _require(getattr(self, name) > 0, name, "a positive number")
        _require(10 <= self.toppra_gridpoints <= GRIDPOINTS_MAX, "toppra_gridpoints",
                 f"an integer in [10, {GRIDPOINTS_MAX}]")


HORIZON_MAX = 200
"""Longest MPC horizon accepted [periods] (the QP grows as N²; 200 is ~30 × the default's size)."""
GRIDPOINTS_MAX = 100_000
"""Most toppra gridpoints accepted."""
WEIGHT_MIN, WEIGHT_MAX = 1e-9, 1e9
"""Accepted range of an MPC weight [-] (beyond it the QP is ill-conditioned in double precision)."""

PRESETS: tuple[str, ...] = ("tracking-priority", "paper")
QP_SOLVERS: tuple[str, ...] = ("daqp", "clarabel")


@dataclass(frozen=True)
class ControllerSettings:
    """MPC settings (seed paper Table 3, and what gravcomp adds).

    Attributes:
        horizon_steps: prediction horizon N [periods].
        q_position, q_offset, q_balance: the state weights by kind, for any number of units n: the
            units' positions (states 1–2n), the winch offsets (2n+1–3n) and the balance states
            (3n+1–5n−4) [-] (for three units states 1–6, 7–9 and 10–11: Table 3's 0.1, 0.01, 0.1).
        r_beam, r_offset, r_slider: the input-increment weights by kind (each unit's ``xa``, ``xb``,
            ``za``) [-] (Table 3's 10, 1, 10).
        q_diag: (5n−4,) state weights one by one, instead of the kinds (None: the kinds); states
            in the model's order (:attr:`gravcomp.pipeline.axes.UnitLayout.state_names`).
        r_diag: (3n,) input-increment weights one by one (None: the kinds), inputs in input order
            ``[xa1, xb1, za1, xa3, xb3, za3, xa5, xb5, za5]`` for three units.
        preset: ``tracking-priority`` (units' global x, z follow the reference by construction; the
            QP moves the offsets alone) or ``paper`` (Table 3's Q and R on all nine inputs).
        clearance_m: every margin is kept ≥ this in the QP, where the reference allows it [m].
        solver: QP solver when the unconstrained optimum breaks a constraint: ``daqp``
            (active set, warm-started) or ``clarabel`` (interior point).
        tracking_gain: gain α of the input-bias estimate of ``tracking-priority`` [1/period]
            (:mod:`gravcomp.mpc.estimator`; the tracking correction cancels the bias); checked for
            stability against a delay one model delay longer than modelled.
        reactive_threshold_m, reactive_hysteresis_m: the reactive baseline moves its offsets when a
            margin falls below the threshold and backs off above threshold + hysteresis [m].
        plan_backoff_m: the MPC keeps every margin ≥ the plan's less this, where the plan holds
            more than the clearance [m].
    """

    horizon_steps: int = 10
    q_position: float = 0.1
    q_offset: float = 0.01
    q_balance: float = 0.1
    r_beam: float = 10.0
    r_offset: float = 1.0
    r_slider: float = 10.0
    q_diag: tuple[float, ...] | None = None
    r_diag: tuple[float, ...] | None = None
    preset: str = "tracking-priority"
    clearance_m: float = 0.02
    solver: str = "daqp"
    tracking_gain: float = 0.25
    reactive_threshold_m: float = 0.1
    reactive_hysteresis_m: float = 0.05
    plan_backoff_m: float = 0.005

    def __post_init__(self) -> None:
        _require(1 <= self.horizon_steps <= HORIZON_MAX, "horizon_steps", f"an integer in [1, {HORIZON_MAX}]")
        _require(self.preset in PRESETS, "preset", f"one of {PRESETS}, got {self.preset!r}")
        _require(self.solver in QP_SOLVERS, "solver", f"one of {QP_SOLVERS}, got {self.solver!r}")
        _require(self.clearance_m >= 0, "clearance_m", "a clearance ≥ 0 [m]")
        _require(0 < self.tracking_gain <= 1, "tracking_gain", "a gain in (0, 1] [per period]")
        _require(self.reactive_threshold_m > 0, "reactive_threshold_m", "a positive threshold [m]")
        _require(self.reactive_hysteresis_m >= 0, "reactive_hysteresis_m", "a hysteresis ≥ 0 [m]")
        _require(self.plan_backoff_m >= 0, "plan_backoff_m", "a back-off ≥ 0 [m]")
        for key in ("q_position", "q_offset", "q_balance"):
            _require(0 <= getattr(self, key) <= WEIGHT_MAX, key, f"a weight in [0, {WEIGHT_MAX:g}]")
        for key in ("r_beam", "r_offset", "r_slider"):
            _require(WEIGHT_MIN <= getattr(self, key) <= WEIGHT_MAX, key,
                     f"a weight in [{WEIGHT_MIN:g}, {WEIGHT_MAX:g}]")
        if self.q_diag is not None:
            _require(all(0 <= w <= WEIGHT_MAX for w in self.q_diag), "q_diag",
                     f"{len(self.q_diag)} weights in [0, {WEIGHT_MAX:g}]")
        if self.r_diag is not None:
            _require(all(WEIGHT_MIN <= w <= WEIGHT_MAX for w in self.r_diag), "r_diag",
                     f"{len(self.r_diag)} weights in [{WEIGHT_MIN:g}, {WEIGHT_MAX:g}]")

    def state_weights(self, layout: UnitLayout) -> np.ndarray:
        """(5n−4,) the diagonal of Q for the layout's n units: ``q_diag``, else the kinds."""
        if self.q_diag is not None:
            return np.asarray(self.q_diag, dtype=float)
        n = layout.n_units
        return np.array([self.q_position] * (2 * n) + [self.q_offset] * n + [self.q_balance] * (2 * n - 4))

    def input_weights(self, layout: UnitLayout) -> np.ndarray:
        """(3n,) the diagonal of R for the layout's n units: ``r_diag``, else the kinds."""
        if self.r_diag is not None:
            return np.asarray(self.r_diag, dtype=float)
        return np.array([self.r_beam, self.r_offset, self.r_slider] * layout.n_units)


@dataclass(frozen=True)
class PlanSettings:
    """The optimal-avoidance plan (``[plan]``, :mod:`gravcomp.pipeline.plan`).

    Attributes:
        margin_target_m: every margin is planned ≥ ``min(m*(t) − backoff_m, margin_target_m)`` where
            the limits allow, m* the best achievable worst margin at that sample [m].
        backoff_m: how far below m* the target may sit (room for balance) [m].
        travel_reserve_m: slider travel the plan leaves unused at each end [m].
        limit_reserve: share of every winch and beam speed and acceleration limit the plan leaves
            unused (headroom for the arm's deviations and the tracking correction) [-].
        knot_step_s: spacing of the knots of the plan's quadratic B-spline [s].
        balance_weight: weight of the balance states' mean square ``s10² + s11²`` [-].
        motion_weight_s2: weight of the offsets' mean squared speed, relative to balance [s²].
    """

    margin_target_m: float = 0.5
    backoff_m: float = 0.01
    travel_reserve_m: float = 0.0
    limit_reserve: float = 0.05
    knot_step_s: float = 0.08
    balance_weight: float = 1.0
    motion_weight_s2: float = 0.01

    def __post_init__(self) -> None:
        _require(self.margin_target_m > 0, "margin_target_m", "a positive margin [m]")
        _require(self.backoff_m >= 0, "backoff_m", "a back-off ≥ 0 [m]")
        _require(self.travel_reserve_m >= 0, "travel_reserve_m", "a reserve ≥ 0 [m]")
        _require(0 <= self.limit_reserve < 1, "limit_reserve", "a share in [0, 1)")
        _require(self.knot_step_s > 0, "knot_step_s", "a positive knot spacing [s]")
        _require(self.balance_weight > 0, "balance_weight", "a positive weight")
        _require(self.motion_weight_s2 >= 0, "motion_weight_s2", "a weight ≥ 0 [s²]")


@dataclass(frozen=True)
class PlantSettings:
    """The simulated rig of a rehearsal: 3n axes (nine for three units), each with these imperfections.

    Attributes:
        delay_s: transport delay of every axis [s], any value in [0, :data:`DELAY_MAX_S`]
            (default τ; below one period it acts as one period, :mod:`gravcomp.mpc.plant`).
        servo_lag_s: first-order servo time constant [s]; 0 = none.
        gain: (3n,) per-axis gain on commanded increments [-] in input order ``xa1, xb1, za1, xa3,
            …``, or (1,) one for every axis (a number in the file); 1 = none.
        saturate: whether each axis saturates at its speed and acceleration limits.
        encoder_resolution_m: quantisation of the measured positions [m]; 0 = none.
        noise_std_m: standard deviation of the Gaussian measurement noise [m]; 0 = none.
        seed: seed of the noise generator.
    """

    delay_s: float | None = None
    servo_lag_s: float = 0.002
    gain: tuple[float, ...] = (1.0,)
    saturate: bool = True
    encoder_resolution_m: float = 1e-6
    noise_std_m: float = 2e-6
    seed: int = 1

    def __post_init__(self) -> None:
        _require(self.delay_s is None or 0 <= self.delay_s <= DELAY_MAX_S, "delay_s",
                 f"a delay in [0, {DELAY_MAX_S}] s")
        _require(0 <= self.servo_lag_s <= SERVO_LAG_MAX_S, "servo_lag_s",
                 f"a time constant in [0, {SERVO_LAG_MAX_S}] s")
        _require(len(self.gain) >= 1 and all(GAIN_RANGE[0] <= g <= GAIN_RANGE[1] for g in self.gain), "gain",
                 f"a gain in [{GAIN_RANGE[0]}, {GAIN_RANGE[1]}] or one per axis")
        _require(self.encoder_resolution_m == 0 or RESOLUTION_RANGE_M[0] <= self.encoder_resolution_m
                 <= RESOLUTION_RANGE_M[1], "encoder_resolution_m",
                 f"0 or a resolution in [{RESOLUTION_RANGE_M[0]:g}, {RESOLUTION_RANGE_M[1]:g}] m")
        _require(0 <= self.noise_std_m <= NOISE_MAX_M, "noise_std_m",
                 f"a standard deviation in [0, {NOISE_MAX_M:g}] m")


@dataclass(frozen=True)
class ArmSettings:
    """The arm as the rig really sees it in a rehearsal (``[arm]``, :mod:`gravcomp.mpc.arm`): how it
    deviates from its planned trajectory and how its interfaces are measured. Every default is
    zero: the arm follows the plan exactly and is measured perfectly.

    Attributes:
        start_delay_s: the arm starts this late (negative: early) [s].
        speed_error: the arm runs at ``1 + speed_error`` of the planned timing [-] (0.02: 2 % fast).
        path_offset_m: (2,) a constant offset of every interface, x and z in frame A [m].
        measurement_noise_m: standard deviation of the interfaces' measurement noise (LiDAR), per
            coordinate [m].
        measurement_latency_s: the interfaces' measurement is this old when it arrives [s] (a
            calibrated figure: the rig's estimate of the arm's progress compensates it).
    """

    start_delay_s: float = 0.0
    speed_error: float = 0.0
    path_offset_m: tuple[float, ...] = (0.0, 0.0)
    measurement_noise_m: float = 0.0
    measurement_latency_s: float = 0.0

    def __post_init__(self) -> None:
        _require(abs(self.start_delay_s) <= ARM_DELAY_MAX_S, "start_delay_s",
                 f"a delay of at most ±{ARM_DELAY_MAX_S:g} s")
        _require(abs(self.speed_error) <= ARM_SPEED_ERROR_MAX, "speed_error",
                 f"a share in [−{ARM_SPEED_ERROR_MAX:g}, {ARM_SPEED_ERROR_MAX:g}] of the planned speed")
        _require(len(self.path_offset_m) == 2 and all(abs(v) <= ARM_OFFSET_MAX_M for v in self.path_offset_m),
                 "path_offset_m", f"[x, z] of at most ±{ARM_OFFSET_MAX_M:g} m each")
        _require(0 <= self.measurement_noise_m <= NOISE_MAX_M, "measurement_noise_m",
                 f"a standard deviation in [0, {NOISE_MAX_M:g}] m")
        _require(0 <= self.measurement_latency_s <= DELAY_MAX_S, "measurement_latency_s",
                 f"a latency in [0, {DELAY_MAX_S:g}] s")

    @property
    def nominal(self) -> bool:
        """The arm follows its plan exactly and is measured perfectly (every key zero)."""
        return (self.start_delay_s == 0 and self.speed_error == 0 and not any(self.path_offset_m)
                and self.measurement_noise_m == 0 and self.measurement_latency_s == 0)


ARM_DELAY_MAX_S = 10.0
"""Largest start delay of the arm accepted [s]."""
ARM_SPEED_ERROR_MAX = 0.2
"""Largest speed error of the arm accepted [-] (a fifth off its timing is a different campaign)."""
ARM_OFFSET_MAX_M = 0.2
"""Largest path offset of the interfaces accepted [m]."""

PERIOD_RANGE_S = (1e-4, 1.0)
"""Accepted range of the control period [s]."""
DELAY_MAX_S = 1.0
"""Largest plant or fault delay accepted [s] (a rig a second late is not a rig to rehearse)."""
SERVO_LAG_MAX_S = 10.0
"""Largest servo time constant accepted [s]."""
GAIN_RANGE = (0.1, 10.0)
"""Accepted range of the plant's per-axis gain [-]."""
RESOLUTION_RANGE_M = (1e-9, 1e-2)
"""Accepted range of a non-zero encoder resolution [m] (below 1 nm is below float precision on a
metre axis; above 1 cm is not an encoder)."""
NOISE_MAX_M = 0.01
"""Largest measurement noise standard deviation accepted [m]."""


@dataclass(frozen=True)
class SupervisorSettings:
    """The interlock that stops the rig (``[supervisor]``, :mod:`gravcomp.mpc.supervisor`).

    Attributes:
        delay_max_s: the prior on the rig's worst lag (transport delay plus servo lag) [s], used
            for the braking distance until the rig has shown its own.
        floor_m: the stop comes when a margin could fall below this within the braking [m]
            (below the controller's clearance).
        learn: whether the lag is learnt from the residual between commands and measurements.
    """

    delay_max_s: float = 0.05
    floor_m: float = 0.005
    learn: bool = True

    def __post_init__(self) -> None:
        _require(0 <= self.delay_max_s <= DELAY_MAX_S, "delay_max_s", f"a delay in [0, {DELAY_MAX_S}] s")
        _require(0 <= self.floor_m <= 1.0, "floor_m", "a floor in [0, 1] m")


FAULT_NAMES: tuple[str, ...] = ("dropout", "noise-burst", "stuck-axis", "delay-mismatch", "slow-axis",
                                 "solver-fail", "reference-jump")
FAULT_CHANNELS: tuple[str, ...] = ("controller", "interlock", "both")
FACTOR_MAX = 1000.0
"""Largest fault factor accepted (a noise burst of ×1000) [-]."""
JUMP_MAX_M = 10.0
"""Largest reference jump a fault may inject [m]."""
DEFAULT_FAULT_DURATION_S = 2.0
"""A fault given with a start and no end lasts this long [s]."""


@dataclass(frozen=True)
class Fault:
    """A fault injected into a rehearsal (``--fault`` or the campaign's ``[[faults]]``).

    Attributes:
        name: one of :data:`FAULT_NAMES`.
        start_s, end_s: the window [s] (``end_s`` > ``start_s``).
        axis: the axis concerned (``xa1`` … ``za5``) or ``all`` (dropout, stuck-axis, slow-axis).
        factor: noise-burst: noise multiplier [-]; slow-axis: the remaining share of the speed limit
            [-] (≤ 1); 0: the fault's default.
        delay_s: delay-mismatch: the plant's delay during the window [s], used as given.
        jump_m: reference-jump: how far the second unit's reference (unit 3's) steps in x [m].
        channel: dropout: whose sensors stop reporting, ``controller`` (default), ``interlock``
            (the supervisor's) or ``both``.
    """

    name: str
    start_s: float = 0.0
    end_s: float = DEFAULT_FAULT_DURATION_S
    axis: str = ""
    factor: float = 0.0
    delay_s: float = 0.02
    jump_m: float = 0.3
    channel: str = "controller"

    def __post_init__(self) -> None:
        _require(self.name in FAULT_NAMES, "name", f"one of {', '.join(FAULT_NAMES)}, got {self.name!r}")
        _require(0 <= self.start_s < self.end_s, "start_s", f"a window with 0 ≤ start < end, got "
                 f"{self.start_s}..{self.end_s}")
        _require(self.axis in ("", "all") or re.fullmatch(r"(xa|xb|za)[1-9][0-9]*", self.axis) is not None, "axis",
                 f"all or an axis xa{{unit}}, xb{{unit}} or za{{unit}} ({', '.join(AXIS_NAMES)} for units 1, 3, 5), "
                 f"got {self.axis!r}")
        _require(0 <= self.factor <= FACTOR_MAX, "factor", f"a factor in [0, {FACTOR_MAX:g}]")
        _require(self.name != "slow-axis" or self.factor <= 1, "factor",
                 "a share of the speed limit in [0, 1] (0: the default 0.2)")
        _require(0 < self.delay_s <= DELAY_MAX_S, "delay_s", f"a delay in (0, {DELAY_MAX_S}] s")
        _require(abs(self.jump_m) <= JUMP_MAX_M, "jump_m", f"a jump of at most {JUMP_MAX_M} m")
        _require(self.channel in FAULT_CHANNELS, "channel", f"one of {', '.join(FAULT_CHANNELS)}")

    @property
    def axis_or_default(self) -> str:
        return self.axis or {"dropout": "all", "stuck-axis": "xb1", "slow-axis": "xb1"}.get(self.name, "all")

    @property
    def factor_or_default(self) -> float:
        return self.factor or {"noise-burst": 20.0, "slow-axis": 0.2}.get(self.name, 1.0)

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s


def parse_fault(spec: str, where: tuple[str, str] | None = None) -> Fault:
    """``NAME[@START_S[:END_S]]`` → :class:`Fault`.

    Raises:
        InputError: at ``where`` (the source and the key: default ``("fault", spec)``; the command
            passes its option) with what was expected.
    """
    source, key = where if where is not None else ("fault", spec)
    name, _, window = spec.partition("@")
    try:
        start_text, _, end_text = window.partition(":")
        start = float(start_text) if start_text else 0.0
        end = float(end_text) if end_text else start + DEFAULT_FAULT_DURATION_S
        return Fault(name=name.strip(), start_s=start, end_s=end)
    except ValueError:
        raise InputError(source, key, "NAME[@START_S[:END_S]] with numbers in seconds") from None
    except InputError as exc:
        raise InputError(source, key, exc.expected) from None


@dataclass(frozen=True)
class Campaign:
    """A validated campaign.

    Attributes:
        path: the campaign file (absolute). sha256: hex digest of its bytes.
        name: campaign name. urdf_path, keyframes_path: resolved absolute paths.
        joints: URDF joint names mapped to the keyframe columns j1..jn (empty: every actuated
            joint of the URDF, in order).
        interfaces: one per unit, ordered by unit id (left to right); the paper's rig has units 1,
            3, 5. Any N ≥ 2 distinct ids give a reference, a check and a plan
            (:func:`gravcomp.pipeline.feasibility.check_units`), a rehearsal, a design review and a
            placement search; the three-unit check (with its elastic schedule and balance bound)
            takes three units (:meth:`require_three_units`).
    """

    path: Path
    sha256: str
    name: str
    urdf_path: Path
    keyframes_path: Path
    joints: tuple[str, ...]
    interfaces: tuple[Interface, ...]
    mount: Mount
    rig: Rig
    timing: Timing
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    plant: PlantSettings = field(default_factory=PlantSettings)
    arm: ArmSettings = field(default_factory=ArmSettings)
    plan: PlanSettings = field(default_factory=PlanSettings)
    supervisor: SupervisorSettings = field(default_factory=SupervisorSettings)
    faults: tuple[Fault, ...] = ()

    @property
    def layout(self) -> UnitLayout:
        """The units of the interfaces (:class:`gravcomp.pipeline.axes.UnitLayout`)."""
        return UnitLayout(tuple(i.unit for i in self.interfaces))

    def require_three_units(self, what: str) -> None:
        """``what`` is written for the paper's three units (1, 3, 5) today: InputError otherwise."""
        units = tuple(i.unit for i in self.interfaces)
        if units != UNITS:
            raise InputError(self.path, "interfaces", f"units {', '.join(map(str, UNITS))} for {what} (the "
                             "three-unit check with its elastic schedule; `gravcomp reference`, `check`, `rehearse`, "
                             f"`model` and `place` take any N), got {', '.join(map(str, units))}")

    def __post_init__(self) -> None:
        units = tuple(i.unit for i in self.interfaces)
        _require(len(units) >= 2 and len(set(units)) == len(units) and list(units) == sorted(units), "interfaces",
                 f"at least two interfaces of distinct units, ordered by id, got units {units}")
        lay = UnitLayout(units)
        for i, fault in enumerate(self.faults):
            _require(fault.axis in ("", "all", *lay.axis_names), f"faults[{i}].axis",
                     f"all or one of {', '.join(lay.axis_names)}, got {fault.axis!r}")
        _require(len(self.plant.gain) in (1, lay.n_axes), "plant.gain",
                 f"a gain or {lay.n_axes} of them (one per axis)")
        for key, size in (("q_diag", lay.n_states), ("r_diag", lay.n_axes)):
            given = getattr(self.controller, key)
            _require(given is None or len(given) == size, f"controller.{key}",
                     f"{size} weights for units {', '.join(map(str, units))}")
        _require(self.plan.travel_reserve_m < self.rig.slider_travel_m, "plan.travel_reserve_m",
                 f"a reserve below the slider travel {self.rig.slider_travel_m} m")
        _require(self.supervisor.floor_m < self.controller.clearance_m or self.controller.clearance_m == 0,
                 "supervisor.floor_m", f"a floor below the controller's clearance ({self.controller.clearance_m} m)")

    @property
    def plant_delay_s(self) -> float:
        """The simulated axes' delay: ``plant.delay_s``, or the rig's τ when not set [s]."""
        return self.rig.delay_s if self.plant.delay_s is None else self.plant.delay_s


# --------------------------------------------------------------------------- TOML reading

_REQUIRED = object()


@functools.cache
def _known_keys() -> frozenset[str]:
    """Every key a campaign file may hold, in any table (a key a reader would take is no typo of
    another)."""
    tables = ("campaign", "interfaces", "mount", "rig", "winch", "beam", "slider", "timing", "controller",
              "plant", "supervisor", "arm", "plan", "faults")
    readers = ("name", "urdf", "robot", "keyframes", "joints", "unit", "link", "offset_m", "travel_min_m",
               "travel_max_m", "speed_max_m_s", "accel_max_m_s2", "q_diag", "r_diag", "gain", "start_s", "end_s")
    classes = (AxisLimits, Interface, Cables, Mount, Rig, Timing, ControllerSettings, PlanSettings, PlantSettings,
               ArmSettings, SupervisorSettings, Fault)
    fields = {f.name for cls in classes for f in dataclasses.fields(cls)}
    return frozenset((*tables, *readers, *fields))


class _Table:
    """Reads one TOML table with typed, unit-named keys and rejects unknown ones."""

    def __init__(self, source: Path, name: str, data: Any) -> None:
        self.source = source
        self.name = name
        if not isinstance(data, dict):
            raise InputError(source, name, "a table")
        self.data = data
        self.seen: set[str] = set()

    def _where(self, key: str) -> str:
        return f"{self.name}.{key}" if self.name else key

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = _REQUIRED) -> Any:
        self.seen.add(key)
        if key not in self.data:
            if default is _REQUIRED:
                near = difflib.get_close_matches(key, [k for k in self.data if k not in _known_keys()], n=1)
                hint = f"; the table has the unknown key {near[0]!r}: did you mean {key!r}?" if near else ""
                raise InputError(self.source, self._where(key), f"missing (required key{hint})")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = _REQUIRED, *, positive: bool = False) -> float:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(self.source, self._where(key), f"a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise InputError(self.source, self._where(key), f"a finite number, got {value!r}")
        if positive and value <= 0:
            raise InputError(self.source, self._where(key), f"a positive number, got {value!r}")
        return value

    def integer(self, key: str, default: Any = _REQUIRED) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(self.source, self._where(key), f"an integer, got {value!r}")
        return value

    def boolean(self, key: str, default: Any = _REQUIRED) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise InputError(self.source, self._where(key), f"true or false, got {value!r}")
        return value

    def string(self, key: str, default: Any = _REQUIRED) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise InputError(self.source, self._where(key), f"a string, got {value!r}")
        return value

    def numbers(self, key: str, length: int, default: Any = _REQUIRED) -> tuple[float, ...]:
        value = self.raw(key, default)
        ok = (isinstance(value, list | tuple) and len(value) == length
              and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value))
        if not ok or not all(math.isfinite(float(v)) for v in value):
            raise InputError(self.source, self._where(key), f"a list of {length} finite numbers, got {value!r}")
        return tuple(float(v) for v in value)

    def strings(self, key: str, default: Any = _REQUIRED) -> tuple[str, ...]:
        value = self.raw(key, default)
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise InputError(self.source, self._where(key), f"a list of strings, got {value!r}")
        return tuple(value)

    def table(self, key: str, default: Any = _REQUIRED) -> _Table:
        value = self.raw(key, default)
        return _Table(self.source, self._where(key), value)

    def path(self, key: str, base: Path) -> Path:
        rel = self.string(key)
        try:
            path = (base / rel).resolve()
        except (OSError, RuntimeError) as exc:
            raise InputError(self.source, self._where(key), f"a path that resolves ({exc})") from None
        if not path.is_file():
            raise InputError(self.source, self._where(key), f"an existing file, {path} does not exist")
        return path

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.seen)
        if unknown:
            raise InputError(self.source, self._where(unknown[0]),
                             f"unknown key (known: {', '.join(sorted(self.seen))})")


def _build(source: Path, where: str, cls: type, **kwargs: Any) -> Any:
    """Construct a parameter dataclass, re-labelling its validation errors with the file."""
    try:
        return cls(**kwargs)
    except InputError as exc:
        key = f"{where}.{exc.where}" if where else exc.where
        raise InputError(source, key, exc.expected) from None


def _read(t: _Table, cls: type, **given: Any) -> Any:
    """A parameter dataclass from a table: each field read by its type, with its default when the
    key is absent (``given`` fields are not read); unknown keys are refused."""
    hints = typing.get_type_hints(cls)
    kwargs = dict(given)
    for f in dataclasses.fields(cls):
        if f.name in kwargs:
            continue
        default: Any = f.default if f.default is not dataclasses.MISSING else _REQUIRED
        hint = hints[f.name]
        if hint is bool:
            kwargs[f.name] = t.boolean(f.name, default)
        elif hint is int:
            kwargs[f.name] = t.integer(f.name, default)
        elif hint is float:
            kwargs[f.name] = t.number(f.name, default)
        elif hint is str:
            kwargs[f.name] = t.string(f.name, default)
        elif hint == tuple[float, ...]:
            kwargs[f.name] = t.numbers(f.name, len(default), list(default))
        elif hint == float | None:
            kwargs[f.name] = t.number(f.name) if t.has(f.name) else default
        else:  # pragma: no cover - a field type this reader does not know is a programming error
            raise TypeError(f"{cls.__name__}.{f.name}: {hint}")
    t.done()
    return _build(t.source, t.name, cls, **kwargs)


def _axis(t: _Table, travel: tuple[float, float] | None = None, done: bool = True) -> AxisLimits:
    if travel is None:
        travel = (t.number("travel_min_m"), t.number("travel_max_m"))
    limits = _build(t.source, t.name, AxisLimits, travel_min_m=travel[0], travel_max_m=travel[1],
                    speed_max_m_s=t.number("speed_max_m_s"), accel_max_m_s2=t.number("accel_max_m_s2"))
    if done:
        t.done()
    return limits


def _winch(t: _Table, slider_travel: float) -> tuple[AxisLimits, Cables]:
    """The winch units' axis limits and their cables, from one table (``[rig.winch]``)."""
    axis = _axis(t, (-slider_travel, slider_travel), done=False)
    defaults = Cables()
    cables = _build(t.source, t.name, Cables, **{f.name: t.number(f.name, getattr(defaults, f.name))
                                                 for f in dataclasses.fields(Cables)})
    t.done()
    return axis, cables


def load_campaign(path: str | Path) -> Campaign:
    """Load and validate a campaign TOML file.

    Raises:
        InputError: the file is missing, is not valid TOML, or a key is unknown, missing, of the
            wrong type or out of range; the message names the file and the key.
    """
    source = Path(path)
    check_file(source, "campaign file", CAMPAIGN_MAX_BYTES)
    try:
        with open(source, "rb") as fh:
            doc = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(source, "", f"not valid TOML ({exc})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(source, "", f"cannot be read ({exc})") from None
    base = source.resolve().parent
    root = _Table(source, "", doc)

    c = root.table("campaign")
    name = c.string("name", source.stem)
    if c.has("robot") and c.has("urdf"):
        raise InputError(source, "campaign.robot", "either robot or urdf, not both")
    if c.has("robot"):
        from gravcomp.pipeline.robots import robot_urdf

        urdf_path = robot_urdf(c.string("robot"), source)
    elif c.has("urdf"):
        urdf_path = c.path("urdf", base)
    else:
        raise InputError(source, "campaign.urdf", "missing (required key: a URDF's path, or robot = the name of an "
                         "example-robot-data robot)")
    keyframes_path = c.path("keyframes", base)
    joints = c.strings("joints", [])
    twice = sorted({j for j in joints if joints.count(j) > 1})
    if twice:
        raise InputError(source, "campaign.joints", f"each joint once, {twice[0]!r} is listed twice")
    c.done()

    raw_interfaces = root.raw("interfaces")
    if not isinstance(raw_interfaces, list):
        raise InputError(source, "interfaces", "an array of tables [[interfaces]]")
    interfaces = []
    for i, item in enumerate(raw_interfaces):
        t = _Table(source, f"interfaces[{i}]", item)
        interfaces.append(_build(source, t.name, Interface, unit=t.integer("unit"), link=t.string("link"),
                                 offset_m=t.numbers("offset_m", 3, [0.0, 0.0, 0.0])))
        t.done()
    interfaces.sort(key=lambda i: i.unit)

    mount = _read(root.table("mount", {}), Mount)

    r = root.table("rig")
    slider_travel = r.number("slider_travel_m", positive=True)
    if abs(slider_travel) > RIG_SIZE_MAX_M:   # before the winch's travel, which is made of it
        raise InputError(source, "rig.slider_travel_m", _length_expected(slider_travel))
    winch, cables = _winch(r.table("winch"), slider_travel)
    rig_kwargs = dict(
        period_s=r.number("period_s", positive=True),
        delay_s=r.number("delay_s", positive=True),
        collision_distance_m=r.number("collision_distance_m", positive=True),
        shape_factor=r.number("shape_factor", positive=True),
        avoid_speed_max_m_s=r.number("avoid_speed_max_m_s", positive=True),
        close_speed_min_m_s=r.number("close_speed_min_m_s", positive=True),
        slider_travel_m=slider_travel,
        beam=_axis(r.table("beam")),
        slider=_axis(r.table("slider")),
        winch=winch,
        gravity_m_s2=r.number("gravity_m_s2", 9.81),
        cables=cables,
    )
    r.done()
    rig = _build(source, "rig", Rig, **rig_kwargs)

    timing = _read(root.table("timing", {}), Timing)
    ctl_table = root.table("controller", {})
    try:
        layout: UnitLayout | None = UnitLayout(tuple(i.unit for i in interfaces))
    except ValueError:   # the campaign refuses its units below, naming the key
        layout = None
    sized: dict[str, tuple[float, ...] | None] = {}
    for key, size in (("q_diag", "n_states"), ("r_diag", "n_axes")):
        if layout is None:
            ctl_table.raw(key, None)
            sized[key] = None
        else:   # one weight per state or input of these units
            sized[key] = ctl_table.numbers(key, getattr(layout, size)) if ctl_table.has(key) else None
    controller = _read(ctl_table, ControllerSettings, **sized)
    plant_table = root.table("plant", {})
    gain = plant_table.raw("gain", 1.0)
    one_gain = isinstance(gain, int | float) and not isinstance(gain, bool)
    plant = _read(plant_table, PlantSettings,
                  gain=(float(gain),) if one_gain else plant_table.numbers("gain", layout.n_axes if layout else 9))
    supervisor = _read(root.table("supervisor", {}), SupervisorSettings)
    arm = _read(root.table("arm", {}), ArmSettings)
    plan = _read(root.table("plan", {}), PlanSettings)

    raw_faults = root.raw("faults", [])
    if not isinstance(raw_faults, list):
        raise InputError(source, "faults", "an array of tables [[faults]]")
    faults = []
    for i, item in enumerate(raw_faults):
        t = _Table(source, f"faults[{i}]", item)
        start = t.number("start_s", 0.0)
        end = t.number("end_s") if t.has("end_s") else start + DEFAULT_FAULT_DURATION_S
        faults.append(_read(t, Fault, start_s=start, end_s=end))
    root.done()

    return _build(source, "", Campaign, path=source.resolve(), sha256=sha256_file(source), name=name,
                  urdf_path=urdf_path, keyframes_path=keyframes_path, joints=joints,
                  interfaces=tuple(interfaces), mount=mount, rig=rig, timing=timing,
                  controller=controller, plant=plant, arm=arm, plan=plan, supervisor=supervisor,
                  faults=tuple(faults))
