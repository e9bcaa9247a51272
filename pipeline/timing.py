"""Timing: keyframes → a motion of the joints and the base, sampled at the rig period.

Two modes:

- ``keyframes`` — each segment takes its CSV duration, rest to rest, every joint and base
  coordinate blended by the quintic (minimum-jerk) ``s(u) = 10u³ − 15u⁴ + 6u⁵``; keyframes are
  reached exactly at their times and the blend never leaves the interval between two keyframes.
- ``toppra`` — a C² path through the keyframes (quintic Hermite with shape-preserving slopes and
  zero curvature at the keyframes: a joint that holds still between two keyframes stays still),
  parameterised time-optimally by toppra under the URDF's joint velocity limits, the campaign's
  joint acceleration and base limits, and the rig's per-axis speed and acceleration limits applied
  to the interfaces' x (beams) and z (sliders) motion through the frame Jacobians. The motion
  passes through a keyframe without stopping where some coordinate moves on through it; where
  every coordinate turns back or holds (a corner of the path), it comes to rest there, as any
  motion must, and the path is split into pieces, each retimed from rest to rest.

Both return a :class:`Motion` in the keyframes' convention (joints in column order, base relative
to the mount).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gravcomp.pipeline.campaign import Rig, Timing
from gravcomp.pipeline.errors import InputError, RetimingError
from gravcomp.pipeline.keyframes import Keyframes
from gravcomp.pipeline.kinematics import BASE_DOF, ArmModel

SAMPLE_TIME_TOL_S = 1e-9
"""A campaign duration within this of a whole number of periods counts as one [s]."""

XZ = (0, 2)
"""Indices of the horizontal axes x and z in frame A."""


@dataclass(frozen=True)
class Motion:
    """Joint and base motion sampled at the rig period.

    Attributes:
        t_s: (N,) sample times [s], ``t_s[k] = k T``.
        q, qd, qdd: (N, n) joint positions [rad or m], rates and accelerations, in keyframe
            column order.
        base, based, basedd: (N, 3) base x [m], z [m], yaw [rad] relative to the mount, and their
            first and second time derivatives.
        mode: the timing mode that produced it.
    """

    t_s: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    base: np.ndarray
    based: np.ndarray
    basedd: np.ndarray
    mode: str

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])


SAMPLES_MAX = 1_000_000
"""Most samples a campaign may have (2.8 h at 10 ms; the check's plan and a rehearsal's log grow
with it: about 0.5 GB at this size)."""


def sample_times(duration_s: float, period_s: float) -> np.ndarray:
    """``k T`` for k = 0 … ceil(duration / T); the last sample is at or just past the end.

    Raises:
        InputError: more than :data:`SAMPLES_MAX` samples (toppra's timing named).
    """
    steps = int(np.ceil(duration_s / period_s - SAMPLE_TIME_TOL_S / period_s))
    if steps + 1 > SAMPLES_MAX:
        raise InputError("campaign", "timing", f"a campaign of at most {SAMPLES_MAX} samples "
                         f"({SAMPLES_MAX * period_s:g} s at T = {period_s:g} s), the timing gives {duration_s:g} s")
    return np.arange(steps + 1) * period_s


def quintic_motion(keyframes: Keyframes, period_s: float) -> Motion:
    """Rest-to-rest quintic blend between consecutive keyframes, sampled every ``period_s``."""
    times = keyframes.times_s
    waypoints = np.hstack([keyframes.q, keyframes.base])
    t = sample_times(keyframes.duration_s, period_s)
    te = np.minimum(t, times[-1])
    seg = np.clip(np.searchsorted(times, te, side="right") - 1, 0, len(times) - 2)
    dur = times[seg + 1] - times[seg]
    u = np.clip((te - times[seg]) / dur, 0.0, 1.0)
    s = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
    ds = 30.0 * u**2 * (1.0 - u) ** 2 / dur
    dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / dur**2
    delta = waypoints[seg + 1] - waypoints[seg]
    pos = waypoints[seg] + delta * s[:, None]
    vel = delta * ds[:, None]
    acc = delta * dds[:, None]
    return _split(t, pos, vel, acc, keyframes.q.shape[1], "keyframes")


def _split(t: np.ndarray, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, n: int,
           mode: str) -> Motion:
    """A :class:`Motion` from stacked ``[joints, base]`` samples."""
    return Motion(t_s=t, q=pos[:, :n], qd=vel[:, :n], qdd=acc[:, :n], base=pos[:, n:],
                  based=vel[:, n:], basedd=acc[:, n:], mode=mode)


# --------------------------------------------------------------------------- toppra


class _HermitePath:
    """A C² path through keyframes: one quintic Hermite segment between each two.

    Each coordinate passes through its keyframes with the slopes of the shape-preserving PCHIP
    interpolant (zero at a plateau or a turning point, so a joint that holds still between two
    keyframes does not move) and zero curvature there, so the second derivative is continuous and
    toppra's acceleration limits hold between gridpoints too. A path of two keyframes is the
    straight line between them.
    """

    def __init__(self, ss: np.ndarray, waypoints: np.ndarray) -> None:
        from scipy.interpolate import BPoly, PchipInterpolator

        slopes = PchipInterpolator(ss, waypoints, axis=0).derivative()(ss)
        zeros = np.zeros_like(slopes)
        self._polys = [BPoly.from_derivatives(ss, np.stack([waypoints[:, j], slopes[:, j], zeros[:, j]],
                                                           axis=1))
                       for j in range(waypoints.shape[1])]
        self._d = [[p.derivative(order) if order else p for p in self._polys] for order in range(3)]
        self._interval = np.array([ss[0], ss[-1]])
        self._dof = waypoints.shape[1]

    def __call__(self, s: float | np.ndarray, order: int = 0) -> np.ndarray:
        return np.stack([p(s) for p in self._d[order]], axis=-1)

    @property
    def dof(self) -> int:
        return self._dof

    @property
    def path_interval(self) -> np.ndarray:
        return self._interval


def _toppra_path(ss: np.ndarray, waypoints: np.ndarray):
    """A :class:`_HermitePath` that is also a toppra ``AbstractGeometricPath``."""
    from toppra.interpolator import AbstractGeometricPath

    cls = type("HermiteGeometricPath", (_HermitePath, AbstractGeometricPath), {})
    return cls(ss, waypoints)


STOP_SLOPE_TOL = 1e-12
"""A keyframe where every coordinate's PCHIP slope is below this (relative to the coordinate's
largest slope) is a corner of the path: the motion rests there [-]."""


@dataclass(frozen=True)
class _Piece:
    """Keyframes ``first..last`` retimed from rest to rest (or held, if nothing moves)."""

    first: int
    last: int
    hold: bool


def _pieces(ss: np.ndarray, waypoints: np.ndarray) -> list[_Piece]:
    """Split the keyframes at the path's corners and around segments where nothing moves."""
    from scipy.interpolate import PchipInterpolator

    slopes = np.abs(PchipInterpolator(ss, waypoints, axis=0).derivative()(ss))
    scale = np.maximum(slopes.max(axis=0), np.finfo(float).tiny)
    still = np.all(np.diff(waypoints, axis=0) == 0.0, axis=1)  # (K-1,) segments that hold
    cuts = {0, len(ss) - 1}
    for i in range(1, len(ss) - 1):
        if np.all(slopes[i] <= STOP_SLOPE_TOL * scale) or still[i - 1] or still[i]:
            cuts.add(i)
    return [_Piece(a, b, bool(np.all(still[a:b]))) for a, b in itertools.pairwise(sorted(cuts))]


def _interface_constraints(model: ArmModel, vmax: np.ndarray, amax: np.ndarray):
    """toppra constraints on the interfaces' x and z speed and acceleration in frame A.

    For ``q(s)``: velocity ``J q' ṡ``, acceleration ``J q' s̈ + (J q'' + J̇(q') q') ṡ²``.
    ``vmax``, ``amax``: (6,) limits of ``[x1, z1, x3, z3, x5, z5]`` [m/s], [m/s²].
    """
    from toppra.constraint import DiscretizationType, LinearConstraint
    from toppra.constraint.linear_constraint import canlinear_colloc_to_interpolate

    n = model.n
    cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def coefficients(path, gridpoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = id(gridpoints)
        if key not in cache:
            p, ps, pss = path(gridpoints), path(gridpoints, 1), path(gridpoints, 2)
            q = model.full_coordinates(p[:, :n], model.base_in_frame_a(p[:, n:]))
            qs = model.full_coordinates(ps[:, :n], ps[:, n:])
            qss = model.full_coordinates(pss[:, :n], pss[:, n:])
            a = np.empty((len(gridpoints), 2 * len(model.interfaces)))
            b = np.empty((len(gridpoints), 2 * len(model.interfaces)))
            for k in range(len(gridpoints)):
                a[k] = (model.interface_jacobians(q[k]) @ qs[k])[:, XZ].ravel()
                b[k] = model.interface_accelerations(q[k], qs[k], qss[k])[:, XZ].ravel()
            cache.clear()
            cache[key] = (a, b)
        return cache[key]

    class InterfaceSpeedConstraint(LinearConstraint):
        def __init__(self) -> None:
            super().__init__()
            self.dof = n + BASE_DOF
            self.discretization_type = DiscretizationType.Collocation

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            a, _ = coefficients(path, gridpoints)
            with np.errstate(divide="ignore"):
                sd_max_sq = np.min((vmax / np.abs(a)) ** 2, axis=1)
            xbound = np.column_stack([np.zeros(len(gridpoints)), np.minimum(sd_max_sq, PATH_RATE_MAX**2)])
            return None, None, None, None, None, None, xbound

    class InterfaceAccelerationConstraint(LinearConstraint):
        def __init__(self) -> None:
            super().__init__()
            self.dof = n + BASE_DOF
            self.identical = True
            self.discretization_type = DiscretizationType.Interpolation

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            a, b = coefficients(path, gridpoints)
            F = np.vstack([np.eye(6), -np.eye(6)])
            g = np.concatenate([amax, amax])
            return canlinear_colloc_to_interpolate(a, b, np.zeros_like(a), F, g, None, None,
                                                   gridpoints, identical=True)

    return [InterfaceSpeedConstraint(), InterfaceAccelerationConstraint()]


PATH_RATE_MAX = 1e3
"""Cap on ṡ, the path parameter's rate [nominal s per s] (the path parameter is the keyframes'
nominal time): far above any rate a limit allows, it keeps toppra's problem bounded where the
path's slope is small."""

MIN_PIECE_GRIDPOINTS = 50
"""Least number of toppra gridpoints on one piece of the path."""

TOPPRA_LIMIT_TOL = 1e-3
"""Relative excess over a limit that a sampled toppra motion may show [-] (toppra enforces its
constraints at gridpoints; between them the excess is measured and removed by tightening)."""

TOPPRA_PASSES = 8
"""toppra solves at most this many times, tightening the limits a sample exceeded."""

TIGHTEN_MARGIN = 1.03
"""A limit that was exceeded by a factor r is divided by ``r · TIGHTEN_MARGIN`` for the next pass."""


def _rig_rate_limits(rig: Rig, units: int) -> tuple[np.ndarray, np.ndarray]:
    """(2U,) speed and acceleration limits of the interfaces' ``[x, z]`` unit by unit."""
    vmax = np.tile([rig.beam.speed_max_m_s, rig.slider.speed_max_m_s], units)
    amax = np.tile([rig.beam.accel_max_m_s2, rig.slider.accel_max_m_s2], units)
    return vmax, amax


def keyframe_speed_warning(keyframes: Keyframes, motion: Motion, model: ArmModel) -> str | None:
    """The one line a keyframe-timed motion deserves when a joint moves faster than its URDF
    ``<limit velocity>`` (which keyframes timing does not respect; toppra does): the worst joint,
    its segment's rows of the keyframes CSV (the header is row 1), its peak against its limit;
    None when every joint keeps within its limit (or has none)."""
    vlim = model.velocity_limit[model.column_order]
    ok = np.isfinite(vlim) & (vlim > 0)
    if not np.any(ok) or len(motion.t_s) == 0:
        return None
    ratio = np.where(ok, np.abs(motion.qd) / np.where(ok, vlim, 1.0), 0.0)       # (K, n)
    k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    if ratio[k, j] <= 1.0 + TOPPRA_LIMIT_TOL:
        return None
    segment = int(np.searchsorted(keyframes.times_s, motion.t_s[k], side="left"))   # keyframe it moves to
    segment = min(max(segment, 1), len(keyframes.times_s) - 1)
    revolute = model.column_kinds()[j] == "revolute"
    scale, unit = (180.0 / np.pi, "deg/s") if revolute else (1.0, "m/s")
    return (f"{keyframes.path}: rows {segment + 1}–{segment + 2}: joint {model.column_names()[j]} moves at "
            f"{scale * abs(motion.qd[k, j]):.3g} {unit} against its URDF limit {scale * vlim[j]:.3g} {unit} "
            f"({ratio[k, j]:.2f}×) at {motion.t_s[k]:.2f} s: lengthen the segment or retime with --retime toppra")


def _coordinate_limits(model: ArmModel, timing: Timing) -> tuple[np.ndarray, np.ndarray]:
    """(n + 3,) velocity and acceleration limits of ``[joints in column order, base x, z, yaw]``."""
    n = model.n
    vlim = np.concatenate([model.velocity_limit[model.column_order],
                           [timing.base_speed_max_m_s] * 2, [timing.base_yaw_rate_max_rad_s]])
    alim = np.concatenate([[timing.joint_accel_max_rad_s2] * n,
                           [timing.base_accel_max_m_s2] * 2, [timing.base_yaw_accel_max_rad_s2]])
    names = model.column_names()
    for j in range(n):
        if not (np.isfinite(vlim[j]) and vlim[j] > 0):
            raise InputError(model.urdf_path, f"joint {names[j]!r}", f"a positive <limit velocity> for toppra "
                             f"timing, got {vlim[j]:g}")
    return vlim, alim


@dataclass(frozen=True)
class LimitUsage:
    """Peak |rate| / limit over every sample of a motion (1.0 = at the limit).

    Attributes:
        velocity, acceleration: (n + 3,) joints in column order, then base x, z, yaw.
        interface_velocity, interface_acceleration: (2U,) the interfaces' ``[x, z]`` unit by unit.
    """

    velocity: np.ndarray
    acceleration: np.ndarray
    interface_velocity: np.ndarray
    interface_acceleration: np.ndarray

    @property
    def worst(self) -> float:
        return float(max(a.max() for a in (self.velocity, self.acceleration,
                                           self.interface_velocity, self.interface_acceleration)))


def limit_usage(motion: Motion, model: ArmModel, rig: Rig, timing: Timing) -> LimitUsage:
    """How close a motion comes to each toppra limit, from its analytic rates at every sample."""
    vlim, alim = _coordinate_limits(model, timing)
    vmax, amax = _rig_rate_limits(rig, len(model.interfaces))
    vel = np.hstack([motion.qd, motion.based])
    acc = np.hstack([motion.qdd, motion.basedd])
    q = model.full_coordinates(motion.q, model.base_in_frame_a(motion.base))
    v = model.full_coordinates(motion.qd, motion.based)
    a = model.full_coordinates(motion.qdd, motion.basedd)
    itf_v, itf_a = model.interface_rates(q, v, a)
    return LimitUsage(
        velocity=np.abs(vel).max(axis=0) / vlim,
        acceleration=np.abs(acc).max(axis=0) / alim,
        interface_velocity=np.abs(itf_v[:, :, XZ]).reshape(len(q), len(vmax)).max(axis=0) / vmax,
        interface_acceleration=np.abs(itf_a[:, :, XZ]).reshape(len(q), len(amax)).max(axis=0) / amax)


def _held(value: np.ndarray) -> Callable[[np.ndarray, int], np.ndarray]:
    """``evaluate(t, order)`` of a held piece: ``value`` (n,) at every time of ``t`` (M,) for
    ``order`` 0, zeros for the derivatives → (M, n)."""
    return lambda t, order: np.broadcast_to(value if order == 0 else 0.0 * value, (len(t), len(value))).copy()


def _evaluated(trajectory: Any) -> Callable[[np.ndarray, int], np.ndarray]:
    """``evaluate(t, order)`` of a toppra trajectory: its ``order``-th derivative at ``t`` (M,) → (M, n)."""
    return lambda t, order: np.asarray(trajectory(t, order))


def _retime_pieces(pieces: list[_Piece], ss: np.ndarray, waypoints: np.ndarray, model: ArmModel,
                   limits: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                   gridpoints: int, attempt: int) -> list[tuple[float, Callable[[np.ndarray, int], np.ndarray]]]:
    """toppra on each piece, rest to rest: a list of ``(duration_s, evaluate(t, order))``."""
    import toppra
    import toppra.algorithm
    import toppra.constraint

    vlim, alim, vmax, amax = limits
    out: list[tuple[float, Callable[[np.ndarray, int], np.ndarray]]] = []
    span = ss[-1] - ss[0]
    for piece in pieces:
        a, b = piece.first, piece.last
        if piece.hold:
            out.append((float(ss[b] - ss[a]), _held(waypoints[a])))
            continue
        path = _toppra_path(ss[a:b + 1], waypoints[a:b + 1])
        count = max(MIN_PIECE_GRIDPOINTS, round(gridpoints * (ss[b] - ss[a]) / span))
        grid = np.linspace(ss[a], ss[b], count)
        constraints = [
            toppra.constraint.JointVelocityConstraint(vlim),
            toppra.constraint.JointAccelerationConstraint(
                alim, discretization_scheme=toppra.constraint.DiscretizationType.Interpolation),
            *_interface_constraints(model, vmax, amax),
        ]
        instance = toppra.algorithm.TOPPRA(constraints, path, gridpoints=grid,
                                           parametrizer="ParametrizeConstAccel")
        trajectory = instance.compute_trajectory(0.0, 0.0)
        if trajectory is None:
            code = getattr(instance.problem_data, "return_code", "unknown")
            raise RetimingError(str(code), len(grid),
                                f"keyframes {a + 1}–{b + 1} (CSV rows {a + 2}–{b + 2}), pass {attempt + 1}")
        out.append((float(trajectory.duration), _evaluated(trajectory)))
    return out


def toppra_motion(keyframes: Keyframes, model: ArmModel, rig: Rig, timing: Timing,
                  progress: Callable[[int, int], None] | None = None) -> Motion:
    """Time-optimal motion along a smooth path through the keyframes, sampled every ``rig.period_s``.

    toppra enforces its limits at gridpoints; the sampled motion is then checked at every sample
    (:func:`limit_usage`) and, where a sample exceeds a limit by more than
    :data:`TOPPRA_LIMIT_TOL`, that limit is tightened and the problem solved again.

    Raises:
        RetimingError: toppra returned no trajectory (carries its return code), or the limits
            still were exceeded after :data:`TOPPRA_PASSES` passes.
    """
    ss = keyframes.times_s  # path parameter: the keyframes' nominal times (good scaling)
    waypoints = np.hstack([keyframes.q, keyframes.base])
    n = model.n
    pieces = _pieces(ss, waypoints)
    base_limits = (*_coordinate_limits(model, timing), *_rig_rate_limits(rig, len(model.interfaces)))
    factors = [np.ones_like(limit) for limit in base_limits]
    for attempt in range(TOPPRA_PASSES):
        if progress is not None:
            progress(attempt, TOPPRA_PASSES)
        limits = tuple(limit * f for limit, f in zip(base_limits, factors, strict=True))
        timed = _retime_pieces(pieces, ss, waypoints, model, limits, timing.toppra_gridpoints, attempt)
        starts = np.concatenate([[0.0], np.cumsum([d for d, _ in timed])])
        t = sample_times(float(starts[-1]), rig.period_s)
        which = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(timed) - 1)
        pos = np.empty((len(t), waypoints.shape[1]))
        vel = np.zeros_like(pos)
        acc = np.zeros_like(pos)
        for i, (duration, evaluate) in enumerate(timed):
            sel = which == i
            local = np.minimum(t[sel] - starts[i], duration)
            pos[sel] = evaluate(local, 0)
            inside = t[sel] - starts[i] < duration
            vel[np.flatnonzero(sel)[inside]] = evaluate(local[inside], 1)
            acc[np.flatnonzero(sel)[inside]] = evaluate(local[inside], 2)
        motion = _split(t, pos, vel, acc, n, "toppra")
        usage = limit_usage(motion, model, rig, timing)
        if usage.worst <= 1.0 + TOPPRA_LIMIT_TOL:
            return motion
        ratios = (usage.velocity, usage.acceleration, usage.interface_velocity,
                  usage.interface_acceleration)
        for factor, ratio in zip(factors, ratios, strict=True):
            over = ratio > 1.0 + TOPPRA_LIMIT_TOL
            factor[over] /= ratio[over] * TIGHTEN_MARGIN
    raise RetimingError("LimitsExceeded", timing.toppra_gridpoints,
                        f"a sample still exceeds a limit by {100 * (usage.worst - 1):.2f} % "
                        f"after {TOPPRA_PASSES} passes")
