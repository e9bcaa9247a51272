"""The rig reference: interface trajectories ``x_P`` and the input feed-forward ``u_P``.

For units i ∈ (1, 3, 5) with interface position ``(xc_i, zc_i)`` in frame A (model notes,
"Error model"):

    x_P = [xc1, zc1, xc3, zc3, xc5, zc5, xb1, xb3, xb5, ·, ·]                (11,)
    u_P = [xc1 + τ ẋc1 − ub1, ub1, zc1 + τ żc1, …],   ub_i = xb_i + τ ẋb_i    (9,)

with ``xb`` the planned winch offsets (:mod:`gravcomp.pipeline.plan`, zero until a plan is attached by
:meth:`Reference.with_offsets`): each unit's global x, each slider and each winch is commanded
ahead by the delay τ (velocity feed-forward), and the beam takes the difference. States 10–11 of
``x_P`` depend on the collision boundaries, which the controller knows; here they are 0.

The CSV written by :func:`write_reference` has the columns of
:func:`reference_columns`, SI units, and a ``<stem>.meta.json`` sidecar.
"""

from __future__ import annotations

import csv
import dataclasses
import platform
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gravcomp.pipeline.axes import AXIS_KINDS, UNITS, UnitLayout
from gravcomp.pipeline.campaign import Campaign
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.files import AtomicBatch, check_file, csv_lines, finite_or_raise, json_text, sha256_file
from gravcomp.pipeline.keyframes import Keyframes, excerpt, load_keyframes
from gravcomp.pipeline.kinematics import ArmModel
from gravcomp.pipeline.timing import SAMPLES_MAX, Motion, keyframe_speed_warning, quintic_motion, toppra_motion

if TYPE_CHECKING:
    from gravcomp.pipeline.tension import TensionPlan

UNIFORM_STEP_TOL_S = 1e-7
"""Largest deviation of a reference CSV's time step from its period [s]."""

CSV_FORMAT = "%.12g"
"""Number format of the reference CSV (12 significant digits: well below 1 nm over 10 km)."""



def reference_columns(n_joints: int, units: tuple[int, ...] = UNITS, tensions: bool = False) -> list[str]:
    """The reference CSV header for an arm with ``n_joints`` driven joints and interfaces of the
    units ``units`` (ids, left to right): ``sp{id}_{x,y,z}_m``, ``sp{id}_v{x,y,z}_m_s``, the
    feed-forward ``up_{xa,xb,za}{id}_m`` by kind, then (``tensions``) the cables' planned tensions
    ``tension{id}_N`` (:mod:`gravcomp.pipeline.tension`)."""
    cols = ["t_s", *[f"q{j + 1}_rad" for j in range(n_joints)], "base_x_m", "base_z_m", "base_yaw_rad"]
    cols += [f"sp{u}_{c}_m" for u in units for c in "xyz"]
    cols += [f"sp{u}_v{c}_m_s" for u in units for c in "xyz"]
    cols += [f"up_{a}{u}_m" for a in AXIS_KINDS for u in units]
    if tensions:
        cols += [f"tension{u}_N" for u in units]
    return cols


UNIT_COLUMN = re.compile(r"sp(\d+)_x_m")
"""A unit's first column in a reference CSV: its id."""


@dataclass(frozen=True)
class Reference:
    """A suspension-interface reference sampled at the rig period.

    Attributes:
        t_s: (N,) sample times [s].
        q: (N, n) joint positions in the keyframes' (= URDF's) convention [rad or m].
        base: (N, 3) base x [m], z [m], yaw [rad] in frame A (mount pose included).
        position: (N, U, 3) interface positions ``[sample, unit, xyz]`` in frame A [m], the
            units ``units`` left to right.
        velocity: (N, U, 3) interface velocities in frame A [m/s].
        period_s: T [s]. delay_s: τ [s]. mode: timing mode.
        offsets: (N, U) planned winch offsets [m] and offset_rates: (N, U) their rates [m/s]
            (None: zero, no plan).
        units: the unit ids (default: the paper's 1, 3, 5).
        tension_N: (N, U) the cables' planned tensions [N] (None: the URDF has no inertias).
    """

    t_s: np.ndarray
    q: np.ndarray
    base: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    period_s: float
    delay_s: float
    mode: str
    offsets: np.ndarray | None = None
    offset_rates: np.ndarray | None = None
    units: tuple[int, ...] = UNITS
    tension_N: np.ndarray | None = None

    def __post_init__(self) -> None:
        if np.shape(self.position)[1:] != (len(self.units), 3):
            raise ValueError(f"reference: position (N, {len(self.units)}, 3) for units {self.units}, got "
                             f"{np.shape(self.position)}")

    @property
    def layout(self) -> UnitLayout:
        """The units' layout (:class:`gravcomp.pipeline.axes.UnitLayout`)."""
        return UnitLayout(self.units)

    def with_offsets(self, offsets: np.ndarray, rates: np.ndarray) -> Reference:
        """This reference with planned winch offsets (N, 3) [m] and their rates (N, 3) [m/s]."""
        import dataclasses

        return dataclasses.replace(self, offsets=np.asarray(offsets, dtype=float),
                                   offset_rates=np.asarray(rates, dtype=float))

    def without_offsets(self) -> Reference:
        """This reference with the winch offsets at zero (no plan)."""
        import dataclasses

        return dataclasses.replace(self, offsets=None, offset_rates=None)

    def head(self, samples: int) -> Reference:
        """The first ``samples`` samples of this reference (a shorter campaign)."""
        import dataclasses

        def cut(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[:samples]

        return dataclasses.replace(self, t_s=self.t_s[:samples], q=self.q[:samples], base=self.base[:samples],
                                   position=self.position[:samples], velocity=self.velocity[:samples],
                                   offsets=cut(self.offsets), offset_rates=cut(self.offset_rates),
                                   tension_N=cut(self.tension_N))

    @property
    def planned_offsets(self) -> np.ndarray:
        """(N, U) the planned winch offsets (zero without a plan) [m]."""
        return np.zeros((self.samples, len(self.units))) if self.offsets is None else self.offsets

    @property
    def samples(self) -> int:
        return len(self.t_s)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def x_P(self) -> np.ndarray:
        """(N, 5U−4) state reference: the units' ``xc, zc``, the offsets, balance states 0 (three
        units: ``[xc1, zc1, xc3, zc3, xc5, zc5, xb1, xb3, xb5, 0, 0]``) [m]."""
        n = len(self.units)
        out = np.zeros((self.samples, self.layout.n_states))
        out[:, 0:2 * n] = self.position[:, :, [0, 2]].reshape(self.samples, 2 * n)
        out[:, 2 * n:3 * n] = self.planned_offsets
        return out

    @property
    def xd_P(self) -> np.ndarray:
        """(N, 5U−4) time derivative of :attr:`x_P` (balance states left 0, as in x_P) [m/s]."""
        n = len(self.units)
        out = np.zeros((self.samples, self.layout.n_states))
        out[:, 0:2 * n] = self.velocity[:, :, [0, 2]].reshape(self.samples, 2 * n)
        if self.offset_rates is not None:
            out[:, 2 * n:3 * n] = self.offset_rates
        return out

    @property
    def u_P(self) -> np.ndarray:
        """(N, 3U) input feed-forward ``[xa1, xb1, za1, xa3, …]``: ``xc + τ ẋc − ub``, ``ub = xb + τ ẋb``,
        ``zc + τ żc`` [m] (``ub = 0`` without a plan)."""
        lay = self.layout
        ahead = self.position + self.delay_s * self.velocity
        out = np.zeros((self.samples, lay.n_axes))
        ub = self.planned_offsets.copy()
        if self.offset_rates is not None:
            ub += self.delay_s * self.offset_rates
        out[:, lay.xa] = ahead[:, :, 0] - ub
        out[:, lay.xb] = ub
        out[:, lay.za] = ahead[:, :, 2]
        return out

    def table(self) -> np.ndarray:
        """(N, columns) the CSV body, in :func:`reference_columns` order."""
        u, n = self.u_P, len(self.units)
        inputs = np.column_stack([u[:, 3 * i + AXIS_KINDS.index(a)] for a in AXIS_KINDS for i in range(n)])
        tensions = [] if self.tension_N is None else [self.tension_N]
        return np.column_stack([self.t_s, self.q, self.base,
                                self.position.reshape(self.samples, 3 * n),
                                self.velocity.reshape(self.samples, 3 * n), inputs, *tensions])

    @property
    def columns(self) -> list[str]:
        """The CSV header of this reference (:func:`reference_columns`)."""
        return reference_columns(self.q.shape[1], self.units, tensions=self.tension_N is not None)


PERIOD_TOL_S = 1e-9
"""A reference's time step and the campaign's period agree within this [s]."""


def check_reference(reference: Reference, campaign: Campaign, where: str | Path) -> None:
    """The reference is of the campaign's units and sampled at its period, else InputError at
    ``where``."""
    units = campaign.layout.units
    if reference.units != units:
        raise InputError(where, "header", f"interfaces of the campaign's units {', '.join(map(str, units))}, got "
                         f"{', '.join(map(str, reference.units))}")
    if abs(reference.period_s - campaign.rig.period_s) > PERIOD_TOL_S:
        raise InputError(where, "column 't_s'", f"a time step of the campaign's period {campaign.rig.period_s} s, "
                         f"got {reference.period_s} s")


def compute_reference(model: ArmModel, motion: Motion, period_s: float, delay_s: float,
                      progress: Callable[[int, int], None] | None = None) -> Reference:
    """Interface trajectories of a motion, through Pinocchio FK and frame Jacobians."""
    base_a = model.base_in_frame_a(motion.base)
    q_full = model.full_coordinates(motion.q, base_a)
    v_full = model.full_coordinates(motion.qd, motion.based)
    states = model.interface_states(q_full, v_full, progress=progress)
    return Reference(t_s=motion.t_s, q=motion.q, base=base_a, position=states.position,
                     velocity=states.velocity, period_s=period_s, delay_s=delay_s, mode=motion.mode,
                     units=tuple(itf.unit for itf in model.interfaces))


def campaign_model(campaign: Campaign) -> ArmModel:
    """The campaign's arm model (URDF, driven joints, interfaces, mount)."""
    return ArmModel(campaign.urdf_path, campaign.interfaces, campaign.mount, campaign.joints)


REFERENCE_MAX_BYTES = 1024**3
"""Largest reference CSV read [bytes] (about 3 million samples of a 7-joint arm)."""

def campaign_keyframes(campaign: Campaign, model: ArmModel) -> Keyframes:
    """The campaign's keyframes, checked against the model's joints and their limits."""
    return load_keyframes(campaign.keyframes_path, model.column_kinds(), model.arm_limits(),
                          model.column_names(), min_duration_s=campaign.rig.period_s,
                          max_total_s=SAMPLES_MAX * campaign.rig.period_s)


def build_reference(campaign: Campaign, mode: str | None = None,
                    progress: Callable[[int, int], None] | None = None, tensions: bool = True) -> Reference:
    """Keyframes → timed motion → interface reference, for a whole campaign.

    Args:
        campaign: the campaign.
        mode: ``"keyframes"`` or ``"toppra"``; default the campaign's ``timing.mode``.
        progress: optional callable ``progress(done, total)`` for the FK sweep.
        tensions: with the cables' tension plan (:func:`with_tensions`); False leaves it to the
            caller (``gravcomp check`` plans it beside the offset plan's QP, and the check's
            :func:`tension_plan` of this reference is the same plan).
    """
    model = campaign_model(campaign)
    keyframes = campaign_keyframes(campaign, model)
    mode = mode or campaign.timing.mode
    if mode == "keyframes":
        motion = quintic_motion(keyframes, campaign.rig.period_s)
        too_fast = keyframe_speed_warning(keyframes, motion, model)
        if too_fast is not None:
            warnings.warn(too_fast, stacklevel=2)
    elif mode == "toppra":
        motion = toppra_motion(keyframes, model, campaign.rig, campaign.timing)
    else:
        raise InputError("build_reference", "retime", f"keyframes or toppra, got {mode!r}")
    reference = compute_reference(model, motion, campaign.rig.period_s, campaign.rig.delay_s, progress)
    rise = np.ptp(reference.position[:, :, 1], axis=0)                  # (U,) each interface's range of y
    worst = int(np.argmax(rise))
    if rise[worst] > campaign.rig.cables.vertical_travel_max_m:
        unit, link = reference.units[worst], campaign.interfaces[worst].link
        warnings.warn(f"{campaign.path}: the interface of unit {unit} ({link}) rises and falls by {rise[worst]:.3f} m "
                      f"(y in frame A), more than rig.winch.vertical_travel_max_m = "
                      f"{campaign.rig.cables.vertical_travel_max_m:g} m: the rig follows x and z, the cable takes y; "
                      "is the arm upright? (frame A is y up; a ROS arm is z up: [mount] up_axis = \"z\")", stacklevel=2)
    return with_tensions(reference, campaign, model) if tensions else reference


def with_tensions(reference: Reference, campaign: Campaign, model: ArmModel) -> Reference:
    """The reference with the cables' tension plan (:mod:`gravcomp.pipeline.tension`), or as it is,
    with a warning, when the URDF has no inertias."""
    plan = tension_plan(reference, campaign, model)
    return reference if plan is None else dataclasses.replace(reference, tension_N=plan.tension_N)


def tension_plan(reference: Reference, campaign: Campaign, model: ArmModel | None = None) -> TensionPlan | None:
    """The reference's tension plan (:class:`gravcomp.pipeline.tension.TensionPlan`): its own
    tensions evaluated when it carries them (a file's), else planned; None when the URDF has no
    inertias (with a warning)."""
    from gravcomp.pipeline.tension import campaign_tensions

    top = float(reference.position[:, :, 1].max())
    if campaign.rig.cables.height_m <= top:
        raise InputError(campaign.path, "rig.winch.height_m", f"the drums above every interface (the highest is at "
                         f"y = {top:.3f} m in frame A)")
    model = campaign_model(campaign) if model is None else model
    return campaign_tensions(campaign, model, reference.t_s, reference.q, reference.base, reference.units,
                             reference.tension_N)


# --------------------------------------------------------------------------- files


def package_versions() -> dict[str, str]:
    """Versions of gravcomp and the libraries that shape a reference."""
    out = {"python": platform.python_version()}
    for dist in ("gravcomp", "pin", "numpy", "scipy", "toppra", "example-robot-data"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def meta_path(csv_path: str | Path) -> Path:
    """``<stem>.meta.json`` beside a reference CSV."""
    p = Path(csv_path)
    return p.with_name(p.stem + ".meta.json")


def reference_meta(reference: Reference, campaign: Campaign) -> dict:
    """The sidecar of a reference CSV: provenance and sampling."""
    return {
        "campaign": str(campaign.path),
        "campaign_sha256": campaign.sha256,
        "urdf": str(campaign.urdf_path),
        "urdf_sha256": sha256_file(campaign.urdf_path),
        "keyframes_sha256": sha256_file(campaign.keyframes_path),
        "period_s": reference.period_s,
        "delay_s": reference.delay_s,
        "timing_mode": reference.mode,
        "duration_s": reference.duration_s,
        "samples": reference.samples,
        "joints": len(reference.q[0]),
        "versions": package_versions(),
    }


def write_reference(reference: Reference, path: str | Path, meta: dict) -> Path:
    """Write the reference CSV and its ``.meta.json`` sidecar, both atomically.

    Both files are written to temporary files first and renamed into place together, so a
    failure leaves neither new file and no earlier output damaged.
    """
    path = Path(path)
    header = ",".join(reference.columns)
    sidecar = meta_path(path)
    table = reference.table()
    finite_or_raise(table, reference.columns, path)
    with AtomicBatch() as batch:
        csv_fh, meta_fh = batch.open(path), batch.open(sidecar)
        csv_fh.write("\n".join([header, *csv_lines(table, CSV_FORMAT)]) + "\n")
        meta_fh.write(json_text(meta, sidecar))
    return path


def load_reference(path: str | Path, delay_s: float) -> Reference:
    """Read a reference CSV written by :func:`write_reference`.

    Args:
        path: the CSV.
        delay_s: τ of the campaign it will be used with [s] (``u_P`` is recomputed from it).

    Raises:
        InputError: missing or reordered columns, a non-numeric or non-finite cell, fewer than
            two rows, or a non-uniform time step.
    """
    source = Path(path)
    check_file(source, "reference file", REFERENCE_MAX_BYTES)
    try:
        with open(source, newline="", encoding="utf-8") as fh:
            header = next(csv.reader(fh), None)
    except FileNotFoundError:
        raise InputError(source, "", "reference file does not exist") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(source, "", f"cannot be read as CSV ({type(exc).__name__})") from None
    if not header:
        raise InputError(source, "", "empty file; expected a reference CSV header")
    header = [h.strip() for h in header]
    n = sum(1 for h in header if h.startswith("q") and h.endswith("_rad"))
    units = tuple(sorted(int(m.group(1)) for h in header if (m := UNIT_COLUMN.fullmatch(h))))
    if len(units) < 2 or len(set(units)) != len(units) or min(units) < 1:
        raise InputError(source, "header", "columns sp{id}_x_m … of at least two distinct units (ids ≥ 1), got "
                         f"{', '.join(map(str, units)) or 'none'}")
    tensions = any(h.startswith("tension") for h in header)
    expected = reference_columns(n, units, tensions=tensions)
    if header != expected:
        missing = [c for c in expected if c not in header]
        if missing:
            raise InputError(source, "header", f"missing column {missing[0]!r} (expected {len(expected)} "
                             f"columns: {', '.join(expected)})")
        for i, (got, want) in enumerate(zip(header, expected, strict=False)):
            if got != want:
                raise InputError(source, f"column {i + 1}", f"{want!r}, got {excerpt(got)}")
        raise InputError(source, "header", f"{len(expected)} columns, got {len(header)}")
    try:
        body = np.loadtxt(source, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise InputError(source, "", f"numbers in every cell ({exc})") from None
    if body.shape[0] < 2:
        raise InputError(source, "", f"at least two rows, found {body.shape[0]}")
    bad = np.argwhere(~np.isfinite(body))
    if bad.size:
        r, c = bad[0]
        raise InputError(source, f"row {r + 2}, column {header[c]!r}", "a finite number")
    t = body[:, 0]
    steps = np.diff(t)
    period = float(np.median(steps))
    off = np.nonzero(np.abs(steps - period) > UNIFORM_STEP_TOL_S)[0]
    if period <= 0 or off.size:
        r = int(off[0]) + 3 if off.size else 3
        raise InputError(source, f"row {r}, column 't_s'",
                         f"a uniform time step of {period:.6g} s, got {steps[r - 3]:.6g} s")
    c = 1
    q = body[:, c:c + n]
    c += n
    base = body[:, c:c + 3]
    c += 3
    u = len(units)
    position = body[:, c:c + 3 * u].reshape(-1, u, 3)
    c += 3 * u
    velocity = body[:, c:c + 3 * u].reshape(-1, u, 3)
    tension_N = body[:, -u:] if tensions else None
    return Reference(t_s=t, q=q, base=base, position=position, velocity=velocity,
                     period_s=round(period, 9), delay_s=delay_s, mode="file", units=units, tension_N=tension_N)
