"""Forward kinematics of the arm batched over a reference's samples (NumPy), from the Pinocchio
model's joint placements and axes: the same positions and velocities as Pinocchio's, sample by
sample, to rounding (tested), in a fraction of the time (no Python call per sample).

Every joint must be a chain of one-DOF revolute or prismatic parts (a composite of them, as the
planar base; unaligned axes too); otherwise :func:`kinematics` returns None and the callers take
Pinocchio's own path. Joint j (placement ``t_j, R0_j`` in its parent's frame at q = 0) is a rotation
``R_j`` (K, 3, 3) and an origin ``p_j`` (K, 3) in frame A:

    revolute:   p_j = p_par + R_par t_j,   R_j = R_par R0_j Rot(a_j, q_j)
    prismatic:  p_j = p_par + R_par t_j + R_par R0_j a_j q_j,   R_j = R_par R0_j

An interface at ``r_i = p_P + R_P s_i`` (``s_i`` its placement in its parent joint P) moves at

    ṙ_i = Σ_e  (R_e a_e) × (r_i − o_e) q̇_e  (revolute part e)  or  (R_e a_e) q̇_e  (prismatic)

over the parts e of the joints on the path from the root to P (``R_e a_e`` the part's axis in A,
``o_e`` its origin): Pinocchio's ``J(q) v`` (LOCAL_WORLD_ALIGNED), column by column. The values are
Pinocchio's to rounding; a velocity Pinocchio gives as −0.0 may come out +0.0 (a reference CSV then
reads ``0`` where it read ``-0``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:
    from gravcomp.pipeline.kinematics import ArmModel, InterfaceStates

_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}

CHUNK_SAMPLES = 8192
""":func:`interface_motion` works through a reference this many samples at a time, so that its
memory stays a few tens of MB however long the campaign."""


def _rotated(R: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(K, 3, 3) each ``R[k] Rot(axis, angle[k])`` for the unit ``axis`` (Rodrigues,
    ``Rot = c I + s [a]× + (1 − c) a aᵀ``, so ``R Rot = c R + s R[a]× + (1 − c) (R a) aᵀ``): a few
    elementwise products where NumPy's batched 3 × 3 ``@`` took 2 ms per 8192 samples."""
    x, y, z = axis
    skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    c, s = np.cos(angle)[:, None, None], np.sin(angle)[:, None, None]
    return c * R + s * _times(R, skew) + (1.0 - c) * _apply(R, axis)[:, :, None] * axis[None, None, :]


def _apply(R: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(K, 3) each ``R[k] @ x`` for one (3,) x, as a single matrix-vector product (15 times faster
    than NumPy's batched ``@``)."""
    return (R.reshape(-1, 3) @ np.asarray(x, dtype=float)).reshape(R.shape[:-1])


def _times(R: np.ndarray, M: np.ndarray) -> np.ndarray:
    """(K, 3, 3) each ``R[k] @ M`` for one (3, 3) M, as a single matrix product (NumPy's batched
    ``@`` broadcasting a constant matrix is several times slower, and Pinocchio's matrices are
    column-major views: copied to row-major first, the product is 20 times faster)."""
    return (R.reshape(-1, 3) @ np.ascontiguousarray(M)).reshape(R.shape)


def _one_dof(joint: pin.JointModel) -> tuple[str, np.ndarray] | None:
    """("R" or "P", the unit axis in the joint's frame) of a one-DOF revolute or prismatic joint;
    None for any other kind."""
    name = joint.shortname()
    for kind, prefix in (("R", "JointModelR"), ("P", "JointModelP")):
        if name in (prefix + "X", prefix + "Y", prefix + "Z"):
            return kind, _AXES[name[-1]]
    if name in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        axis = np.asarray(joint.extract().axis, dtype=float)
        return name[10], axis / np.linalg.norm(axis)
    return None


def _chain(joint: pin.JointModel) -> list[tuple[pin.SE3, str, np.ndarray, int]] | None:
    """The joint as a chain of one-DOF joints: (placement before it, kind, axis, its q index); a
    composite joint is its parts in order; None when a part is of another kind."""
    if joint.shortname() == "JointModelComposite":
        comp = joint.extract()
        parts: list[tuple[pin.SE3, str, np.ndarray, int]] = []
        for placement, part in zip(comp.jointPlacements, comp.joints, strict=True):
            one = _one_dof(part)
            if one is None:
                return None
            parts.append((placement, one[0], one[1], joint.idx_q + len(parts)))
        return parts
    one = _one_dof(joint)
    return None if one is None else [(pin.SE3.Identity(), one[0], one[1], joint.idx_q)]


@dataclass(frozen=True)
class Kinematics:
    """The batched forward kinematics of every joint (frame A): rotations R (njoints, K, 3, 3),
    origins p (njoints, K, 3) [m]; the interfaces r (K, U, 3) [m]; each joint's chain of one-DOF
    parts (:func:`_chain`); with ``axes``, each joint's parts as ``(kind, a, o, iv)``: the axis in A
    (K, 3), the part's origin (K, 3) [m] and its index in q, which is its index in v too (:func:`kinematics`
    returns None unless nq = nv) (empty lists without)."""

    R: np.ndarray
    p: np.ndarray
    r: np.ndarray
    chains: list[list[tuple[pin.SE3, str, np.ndarray, int]]]
    parts: list[list[tuple[str, np.ndarray, np.ndarray, int]]]


def kinematics(arm: ArmModel, q_full: np.ndarray, axes: bool = False) -> Kinematics | None:
    """The batched forward kinematics at every sample of ``q_full`` (K, 3 + n) (module docstring;
    ``axes``: also each part's axis and origin, for velocities); None when a joint is of a kind it
    does not know."""
    model = arm.model
    chains = [_chain(model.joints[j]) for j in range(1, model.njoints)]
    known = [c for c in chains if c is not None]
    if len(known) != len(chains) or model.nq != model.nv:   # nq = nv: a part's q index is its v index
        return None
    parts: list[list[tuple[str, np.ndarray, np.ndarray, int]]] = [[] for _ in range(model.njoints)]
    q = np.atleast_2d(np.asarray(q_full, dtype=float))
    K = len(q)
    R = np.empty((model.njoints, K, 3, 3))
    p = np.empty((model.njoints, K, 3))
    R[0], p[0] = np.eye(3), 0.0
    for j, chain in zip(range(1, model.njoints), known, strict=True):
        placement = model.jointPlacements[j]          # the joint in its parent's frame at q = 0
        parent = model.parents[j]
        Rj, pj = _times(R[parent], placement.rotation), p[parent] + _apply(R[parent], placement.translation)
        for inner, kind, axis, iq in chain:
            pj = pj + _apply(Rj, inner.translation)
            Rj = _times(Rj, inner.rotation)
            if axes:      # a revolute part turns about its own axis, through its origin: both as here
                parts[j].append((kind, _apply(Rj, axis), pj, iq))
            if kind == "R":
                Rj = _rotated(Rj, axis, q[:, iq])
            else:
                pj = pj + _apply(Rj, axis) * q[:, iq][:, None]
        R[j], p[j] = Rj, pj
    frames = [model.frames[fid] for fid in arm.frame_ids]
    r = np.stack([p[f.parentJoint] + _apply(R[f.parentJoint], f.placement.translation) for f in frames],
                 axis=1)                                                                          # (K, U, 3)
    return Kinematics(R=R, p=p, r=r, chains=known, parts=parts)


def interface_motion(arm: ArmModel, q_full: np.ndarray, v_full: np.ndarray) -> InterfaceStates | None:
    """The interfaces' positions (K, U, 3) [m] and velocities (K, U, 3) [m/s] in A at every sample of
    ``q_full`` and ``v_full`` (K, 3 + n) (module docstring), :data:`CHUNK_SAMPLES` at a time; None
    when a joint is of a kind :func:`kinematics` does not know."""
    from gravcomp.pipeline.kinematics import InterfaceStates

    model = arm.model
    q = np.atleast_2d(np.asarray(q_full, dtype=float))
    v = np.atleast_2d(np.asarray(v_full, dtype=float))
    parents = [model.frames[fid].parentJoint for fid in arm.frame_ids]
    paths = [[int(j) for j in model.supports[parent] if j > 0] for parent in parents]
    position = np.empty((len(q), len(parents), 3))
    velocity = np.empty((len(q), len(parents), 3))
    for start in range(0, len(q), CHUNK_SAMPLES):
        rows = slice(start, start + CHUNK_SAMPLES)
        kin = kinematics(arm, q[rows], axes=True)
        if kin is None:
            return None
        position[rows] = kin.r
        for i, path in enumerate(paths):
            r = kin.r[:, i]
            total = np.zeros_like(r)
            for j in path:
                for kind, a, o, iv in kin.parts[j]:
                    rate = v[rows, iv][:, None]
                    total += (np.cross(a, r - o) if kind == "R" else a) * rate
            velocity[rows, i] = total
    return InterfaceStates(position=position, velocity=velocity)
