"""What a tracking error costs the arm: the tilted cables' horizontal forces and the torques its
joints feel.

A winch ``e = (e_x, e_z)`` [m] (frame A) away from the point above its interface tilts its cable:
the cable, of length ``L = height_m − y`` [m] (``[rig.winch] height_m``, y the interface's) under
the planned tension ``F`` [N] (:mod:`gravcomp.pipeline.tension`), pulls the interface sideways with

    f = F e / L                                                     [N], horizontal, frame A

(the small-angle form of ``F e / √(L² + |e|²)``: at 1 mm on a 3 m cable they differ by 6e-8 of f);
a space arm in orbit would not feel it. Its joints feel ``τ_j = Σ_i J_iᵀ f_i`` about their axes
[N·m] (:func:`gravcomp.pipeline.statics.joint_torques`). ``e`` is the rehearsal's tracking error
against the true arm (the units' true global x and slider z less the arm's interfaces), so a
controller that tracks better disturbs the arm less, and a stuck axis shows as a tilted cable.
The arm's configuration is the reference's at each sample (the true arm is off it by the arm's
deviations, millimetres against lever arms of metres), its tension and cable length too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gravcomp.pipeline.statics import joint_torques

if TYPE_CHECKING:
    from gravcomp.mpc.rehearsal import RehearsalLog
    from gravcomp.pipeline.campaign import Campaign
    from gravcomp.pipeline.kinematics import ArmModel
    from gravcomp.pipeline.reference import Reference


def tilt_force(tension_N: np.ndarray, error_m: np.ndarray, length_m: np.ndarray) -> np.ndarray:
    """(…, 2) the horizontal force (x, z) [N] of cables under ``tension_N`` (…) [N], their winches
    ``error_m`` (…, 2) [m] off the point above their interfaces, of length ``length_m`` (…) [m]."""
    return (np.asarray(tension_N) / np.asarray(length_m))[..., None] * np.asarray(error_m)


@dataclass(frozen=True)
class Disturbance:
    """The disturbance a rehearsal put on the arm, per row of its log.

    Attributes:
        t_s: (K,) [s]. units: (U,) ids. joint_names: (J,) the URDF's joints.
        force_N: (K, U, 2) each interface's horizontal force (x, z in frame A) [N].
        torque_Nm: (K, J) each joint's torque about its axis [N·m].
    """

    t_s: np.ndarray
    units: tuple[int, ...]
    joint_names: tuple[str, ...]
    force_N: np.ndarray
    torque_Nm: np.ndarray


def disturbance(log: RehearsalLog, reference: Reference, campaign: Campaign, model: ArmModel) -> Disturbance | None:
    """The disturbance of a rehearsal's log (module docstring); None when the reference has no
    tensions (a URDF without inertias)."""
    if reference.tension_N is None:
        return None
    rows = np.minimum(np.arange(len(log.t_s)), reference.samples - 1)
    error = np.stack([log.error_x, log.error_z], axis=2)                      # (K, U, 2)
    length = campaign.rig.cables.height_m - reference.position[rows, :, 1]
    force = tilt_force(reference.tension_N[rows], error, length)
    f3 = np.zeros((len(rows), force.shape[1], 3))
    f3[:, :, 0], f3[:, :, 2] = force[:, :, 0], force[:, :, 1]
    q = model.full_coordinates(reference.q[rows], reference.base[rows])
    names = tuple(model.model.names[j] for j in range(2, model.model.njoints))
    return Disturbance(t_s=log.t_s, units=reference.units, joint_names=names, force_N=force,
                       torque_Nm=joint_torques(model, q, f3))
