"""The arm's static loads under gravity and vertical cable forces, at every sample of a reference.

Frame A has y up; gravity is ``g = (0, −g, 0)`` [m/s²]; each cable pulls its interface straight
up, ``F_i ŷ`` with tension ``F_i`` [N]. The arm hangs at rest at each sample (the static part of
what its joints transmit: velocities and accelerations are slow on a ground-test arm and are left
out). Joint ``j`` transmits to its subtree (the links it carries) the wrench that balances the
subtree's loads; its moment about the joint's origin ``o_j``, in frame A, is affine in the
tensions:

    M_j(F) = (C_j − o_j) × (m_j g)  +  Σ_{i carried by j} (r_i − o_j) × F_i ŷ      [N·m]
           =        M0_j             +  B_j F

with ``m_j`` and ``C_j`` the subtree's mass [kg] and centre of mass [m], ``r_i`` interface i's
position [m], all in A. This is the full 3-D moment (about the joint's axis it is the joint's
torque; across the axis the bearing carries it); its norm does not depend on the frame it is
written in. ``(r − o) × ŷ = (−d_z, 0, d_x)`` for ``d = r − o``: vertical forces make no moment
about y. The base carries what the cables do not: its vertical force is ``m g − Σ F_i`` [N].

:func:`static_loads` computes ``M0`` and ``B`` with a forward kinematics of the joint origins and
bodies' centres of mass batched over the samples (:mod:`gravcomp.pipeline.batched_kinematics`, and
the Pinocchio model's inertias); :func:`static_loads_pinocchio` does the same sample by sample with
Pinocchio's own kinematics and centre-of-mass computations (the reference the batched form is
tested against, and the path for a joint kind the batched form does not know).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from gravcomp.pipeline.batched_kinematics import kinematics
from gravcomp.pipeline.kinematics import ArmModel

UP = np.array([0.0, 1.0, 0.0])
"""ŷ, the cables' direction in frame A (up) [-]."""

@dataclass(frozen=True)
class StaticLoads:
    """The joints' static moments, affine in the cable tensions (module docstring).

    Attributes:
        joint_names: (J,) the arm's joints (the base's root joint excluded), in model order.
        gravity_Nm: (K, J, 3) ``M0_j``, each joint's moment under gravity alone, in A [N·m].
        per_tension_m: (K, J, 3, U) ``B_j``, its moment per newton of each cable [N·m/N = m].
        weight_N: the arm's weight ``m g`` [N].
    """

    joint_names: tuple[str, ...]
    gravity_Nm: np.ndarray
    per_tension_m: np.ndarray
    weight_N: float

    def moments(self, tension_N: np.ndarray) -> np.ndarray:
        """(K, J, 3) the joints' moments [N·m] under tensions (K, U) [N]."""
        K, J, _, U = self.per_tension_m.shape
        cables = self.per_tension_m.reshape(K, 3 * J, U) @ np.asarray(tension_N, dtype=float)[..., None]
        return self.gravity_Nm + cables.reshape(K, J, 3)


def static_loads(arm: ArmModel, q_full: np.ndarray, gravity_m_s2: float) -> StaticLoads:
    """The joints' static moments at every sample of ``q_full`` (K, 3 + n) (module docstring),
    gravity ``gravity_m_s2`` [m/s²] along −y of frame A; batched over the samples (falls back to
    :func:`static_loads_pinocchio` for a joint kind it does not know)."""
    kin = kinematics(arm, q_full)
    if kin is None:
        return static_loads_pinocchio(arm, q_full, gravity_m_s2)
    model = arm.model
    mass = np.array([model.inertias[j].mass for j in range(model.njoints)])
    com = kin.p + np.einsum("jkab,jb->jka", kin.R, np.array([model.inertias[j].lever for j in range(model.njoints)]))
    return _assemble(arm, kin.p, mass, com, kin.r, gravity_m_s2)


def joint_torques(arm: ArmModel, q_full: np.ndarray, force_N: np.ndarray) -> np.ndarray:
    """(K, J) the torque [N·m] (a prismatic joint: the force [N]) each arm joint feels about (along)
    its axis from forces (K, U, 3) [N] in frame A at the interfaces: ``τ_j = Σ_i a_j · ((r_i −
    o_j) × f_i)`` over the interfaces joint j carries (``Σ_i a_j · f_i`` prismatic), the same as
    ``Σ_i J_iᵀ f_i`` with the interfaces' translational Jacobians."""
    model = arm.model
    kin = kinematics(arm, q_full)
    force_N = np.asarray(force_N, dtype=float)
    if kin is None:
        return _joint_torques_pinocchio(arm, q_full, force_N)
    frames = [model.frames[fid].parentJoint for fid in arm.frame_ids]
    out = np.zeros((force_N.shape[0], model.njoints - 2))
    for c, j in enumerate(range(2, model.njoints)):
        _, kind, axis, _ = kin.chains[j - 1][0]
        a = kin.R[j] @ axis                             # the axis in A (a rotation about it keeps it)
        sub = list(model.subtrees[j])
        for i, parent in enumerate(frames):
            if parent in sub:
                lever = np.cross(kin.r[:, i] - kin.p[j], force_N[:, i]) if kind == "R" else force_N[:, i]
                out[:, c] += np.einsum("ka,ka->k", a, lever)
    return out


def _joint_torques_pinocchio(arm: ArmModel, q_full: np.ndarray, force_N: np.ndarray) -> np.ndarray:
    """:func:`joint_torques` sample by sample, ``Σ_i J_iᵀ f_i`` with Pinocchio's frame Jacobians."""
    q = np.atleast_2d(np.asarray(q_full, dtype=float))
    out = np.empty((len(q), arm.model.njoints - 2))
    for k in range(len(q)):
        J = arm.interface_jacobians(q[k])                         # (U, 3, 3 + n)
        out[k] = np.einsum("uav,ua->v", J, force_N[k])[3:]
    return out


def static_loads_pinocchio(arm: ArmModel, q_full: np.ndarray, gravity_m_s2: float) -> StaticLoads:
    """:func:`static_loads` sample by sample with Pinocchio's forward kinematics, frame placements
    and subtree centres of mass (``centerOfMass``)."""
    model, data = arm.model, arm.model.createData()
    q = np.atleast_2d(np.asarray(q_full, dtype=float))
    K = len(q)
    p = np.empty((model.njoints, K, 3))
    com = np.empty((model.njoints, K, 3))
    r = np.empty((K, len(arm.frame_ids), 3))
    for k in range(K):
        pin.forwardKinematics(model, data, q[k])
        pin.updateFramePlacements(model, data)
        for j in range(model.njoints):
            p[j, k] = data.oMi[j].translation
            com[j, k] = data.oMi[j].act(model.inertias[j].lever)
        for i, fid in enumerate(arm.frame_ids):
            r[k, i] = data.oMf[fid].translation
    mass = np.array([model.inertias[j].mass for j in range(model.njoints)])
    return _assemble(arm, p, mass, com, r, gravity_m_s2)


def _assemble(arm: ArmModel, origin: np.ndarray, mass: np.ndarray, com: np.ndarray, r: np.ndarray,
              gravity_m_s2: float) -> StaticLoads:
    """M0 and B from the joints' origins (njoints, K, 3), the bodies' masses (njoints,) and
    centres of mass (njoints, K, 3), and the interfaces (K, U, 3), all in A."""
    model = arm.model
    joints = range(2, model.njoints)             # the arm's joints: universe and the base's root left out
    frames = [model.frames[fid].parentJoint for fid in arm.frame_ids]
    K, U = r.shape[0], r.shape[1]
    g = np.array([0.0, -gravity_m_s2, 0.0])
    M0 = np.zeros((K, len(joints), 3))
    B = np.zeros((K, len(joints), 3, U))
    for c, j in enumerate(joints):
        sub = list(model.subtrees[j])
        m = float(mass[sub].sum())
        if m > 0:
            C = np.einsum("b,bka->ka", mass[sub], com[sub]) / m
            M0[:, c] = np.cross(C - origin[j], m * g)
        for i, parent in enumerate(frames):
            if parent in sub:
                B[:, c, :, i] = np.cross(r[:, i] - origin[j], UP)
    return StaticLoads(joint_names=tuple(model.names[j] for j in joints), gravity_Nm=M0, per_tension_m=B,
                       weight_N=float(mass.sum() * gravity_m_s2))
