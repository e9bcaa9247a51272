"""Pinocchio model of the arm hanging under the rig, and its suspension-interface kinematics.

The URDF is loaded with a composite root joint ``PX · PZ · RY`` that carries the arm base in the
rig's frame A (x, z horizontal, y up): the generalized coordinates are

    q_full = [base_x_A, base_z_A, base_yaw_A, q_1 … q_n]   (m, m, rad, URDF joint units)

so the base pose in A is ``Trans(base_x_A, mount_y, base_z_A) · RotY(base_yaw_A)`` and a frame
Jacobian in ``LOCAL_WORLD_ALIGNED`` gives interface velocities in A with the base's own velocity
included (its three columns), never by finite differences. Joints that the keyframes do not drive
(a gripper's fingers, say) are locked at their neutral position. Each interface is a Pinocchio
operational frame at ``offset_m`` in its URDF link.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import cast
from xml.etree import ElementTree

import numpy as np
import pinocchio as pin

from gravcomp.pipeline.campaign import Interface, Mount
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.files import check_file
from gravcomp.pipeline.keyframes import excerpt

BASE_DOF = 3
"""Generalized coordinates of the base in frame A: x [m], z [m], yaw about +y [rad]."""

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class InterfaceStates:
    """Interface positions and velocities in frame A.

    Attributes:
        position: (N, U, 3) ``[sample, interface (by unit id), (x, y, z)]`` [m].
        velocity: (N, U, 3) same layout [m/s].
    """

    position: np.ndarray
    velocity: np.ndarray


@contextlib.contextmanager
def _native_stderr_captured() -> Iterator[list[str]]:
    """Capture what native code (urdfdom) writes to file descriptor 2 while the block runs."""
    lines: list[str] = []
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines += [ln.strip() for ln in tmp.read().decode(errors="replace").splitlines() if ln.strip()]


URDF_MAX_BYTES = 64 * 1024**2
"""Largest URDF read [bytes] (a robot of thousands of links is a few MB)."""

AXIS_NORM_MIN = 1e-9
"""A joint axis shorter than this has no direction [-]."""

MIMIC_TOL = 1e-9
"""A locked mimic joint must be this close to its relation [rad or m]."""

MOVING_JOINTS = ("revolute", "continuous", "prismatic", "planar", "floating")
"""URDF joint types whose ``<axis>`` is used (a fixed joint's is ignored)."""


def check_urdf_tree(robot: ElementTree.Element, path: Path) -> dict[str, tuple[str, float, float]]:
    """What Pinocchio's parser does not check, or crashes on, checked first: the root is a
    ``<robot>``; link and joint names are unique; every joint's parent and child are links; no link
    has two parents and the links form one tree (no kinematic loop); every moving joint's axis is
    three finite numbers of non-zero length; a ``<mimic>`` names a joint of the URDF.

    Returns:
        the mimic joints: ``{joint: (mimicked joint, multiplier, offset)}`` (Pinocchio ignores
        them; :class:`ArmModel` refuses one that would be wrong).

    Raises:
        InputError: the first of these that fails, naming the joint or link.
    """
    mimics: dict[str, tuple[str, float, float]] = {}
    if robot.tag != "robot":
        raise InputError(path, "", f"a URDF whose root element is <robot>, got {excerpt(robot.tag)}")
    links = [link.get("name", "") for link in robot.findall("link")]
    seen: set[str] = set()
    for name in links:
        if name in seen:
            raise InputError(path, f"link {excerpt(name)}", "a link name used once (it is defined twice)")
        seen.add(name)
    parent_of: dict[str, str] = {}
    joint_names: set[str] = set()
    for joint in robot.findall("joint"):
        name = joint.get("name", "")
        where = f"joint {excerpt(name)}"
        if name in joint_names:
            raise InputError(path, where, "a joint name used once (it is defined twice)")
        joint_names.add(name)
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None or parent.get("link") not in seen or child.get("link") not in seen:
            raise InputError(path, where, "<parent link=…> and <child link=…> naming links of this URDF")
        p, c = parent.get("link", ""), child.get("link", "")
        if c in parent_of:
            raise InputError(path, where, f"a tree of links: link {excerpt(c)} already has parent "
                             f"{excerpt(parent_of[c])} "
                             "(a kinematic loop)")
        if p == c:
            raise InputError(path, where, "a child link other than its parent (a kinematic loop)")
        parent_of[c] = p
        mimic = joint.find("mimic")
        if mimic is not None:
            try:
                mimics[name] = (mimic.get("joint", ""), float(mimic.get("multiplier", "1")),
                                float(mimic.get("offset", "0")))
            except ValueError:
                raise InputError(path, where, "a <mimic> with numeric multiplier and offset") from None
        axis = joint.find("axis")
        if joint.get("type") in MOVING_JOINTS and axis is not None:
            try:
                xyz = [float(v) for v in axis.get("xyz", "1 0 0").split()]
            except ValueError:
                xyz = []
            if len(xyz) != 3 or not all(math.isfinite(v) for v in xyz) or math.hypot(*xyz) < AXIS_NORM_MIN:
                raise InputError(path, where, f"an <axis xyz> of three finite numbers with a direction, got "
                                 f"{excerpt(axis.get('xyz', ''))}")
    rooted: set[str] = set()                # follow parents: a cycle never reaches a root (linear time)
    for link in parent_of:
        chain: set[str] = set()
        node = link
        while node in parent_of and node not in rooted:
            if node in chain:
                raise InputError(path, f"link {excerpt(link)}", "a tree of links (it is on a kinematic loop)")
            chain.add(node)
            node = parent_of[node]
        rooted |= chain
    roots = [name for name in links if name not in parent_of]
    if len(roots) != 1:
        raise InputError(path, "", f"one root link, found {len(roots)}: "
                         f"{', '.join(excerpt(r) for r in roots[:5])}")
    for name, (master, _, _) in mimics.items():
        if master not in joint_names:
            raise InputError(path, f"joint {excerpt(name)}",
                             f"a <mimic joint> naming a joint of this URDF, got {excerpt(master)}")
    return mimics


def _parse_urdf(path: Path, root: pin.JointModel) -> tuple[pin.Model, dict[str, tuple[str, float, float]]]:
    """Pinocchio model of a URDF under the root joint; a file that is not one is bad input.

    The XML is checked first (line and column of the first error); urdfdom's own messages, which
    it prints on the process's stderr, are captured and become part of our one-line error.
    """
    check_file(path, "URDF file", URDF_MAX_BYTES)
    try:
        tree = ElementTree.parse(path)
    except FileNotFoundError:
        raise InputError(path, "", "URDF file does not exist") from None
    except ElementTree.ParseError as exc:
        line, col = exc.position
        raise InputError(path, f"line {line}, column {col}", f"well-formed XML ({exc})") from None
    mimics = check_urdf_tree(tree.getroot(), path)
    with _native_stderr_captured() as native:
        try:
            return pin.buildModelFromUrdf(str(path), root), mimics
        except (ValueError, RuntimeError) as exc:
            error = exc
    detail = "; ".join(native[:2]) or str(error)
    raise InputError(path, "", f"a URDF that Pinocchio can parse ({detail})")


def _joint_kind(joint: pin.JointModel) -> str | None:
    """``"revolute"``, ``"prismatic"`` or None for a joint gravcomp cannot drive from keyframes."""
    name = joint.shortname()
    if joint.nq != 1 or name.startswith("JointModelRUB"):
        return None
    if name.startswith("JointModelR"):
        return "revolute"
    if name.startswith("JointModelP"):
        return "prismatic"
    return None


def _turn_base(model: pin.Model, rotation: np.ndarray) -> None:
    """Turn the URDF's tree on the root joint by ``rotation`` (3, 3) (the mount's roll, pitch and
    up axis, :meth:`gravcomp.pipeline.campaign.Mount.fixed_rotation`): every joint, body inertia
    and frame the root joint carries directly, in place. The root joint's own frame stays."""
    if np.array_equal(rotation, np.eye(3)):
        return
    turn = pin.SE3(np.asarray(rotation, dtype=float), np.zeros(3))
    for j in range(2, model.njoints):
        if model.parents[j] == 1:
            model.jointPlacements[j] = turn * model.jointPlacements[j]
    model.inertias[1] = turn.act(model.inertias[1])
    for i, frame in enumerate(model.frames):
        if frame.parentJoint == 1 and not (frame.type == pin.FrameType.JOINT and frame.name == model.names[1]):
            frame.placement = turn * frame.placement
            model.frames[i] = frame


class ArmModel:
    """The arm of a campaign, with its base in frame A and its interface frames (one per unit).

    Args:
        urdf_path: the URDF file.
        interfaces: the interfaces, ordered by unit id (left to right).
        mount: the mount pose; ``mount.y_m`` is built into the model, x, z and yaw are added to
            the keyframes' base coordinates by :meth:`full_coordinates`.
        joints: URDF joint names driven by keyframe columns j1..jn; empty: every revolute or
            prismatic joint, in model order.

    Raises:
        InputError: the URDF does not parse, a named joint or an interface link is missing, or a
            driven joint is continuous or multi-DOF.
    """

    def __init__(self, urdf_path: str | Path, interfaces: tuple[Interface, ...], mount: Mount,
                 joints: tuple[str, ...] = ()) -> None:
        self.urdf_path = Path(urdf_path)
        self.mount = mount
        root = pin.JointModelComposite()
        root.addJoint(pin.JointModelPX(), pin.SE3(np.eye(3), np.array([0.0, mount.y_m, 0.0])))
        root.addJoint(pin.JointModelPZ())
        root.addJoint(pin.JointModelRY())
        full, mimics = _parse_urdf(self.urdf_path, root)
        _turn_base(full, mount.fixed_rotation())

        candidates = [j for j in range(2, full.njoints) if full.joints[j].nq > 0]
        if joints:
            driven = []
            for name in joints:
                if not full.existJointName(name):
                    raise InputError(self.urdf_path, f"joint {name!r}", "a joint of this URDF "
                                     f"(has: {', '.join(full.names[j] for j in candidates)})")
                driven.append(full.getJointId(name))
        else:
            driven = [j for j in candidates if _joint_kind(full.joints[j]) is not None]
        for j in driven:
            if _joint_kind(full.joints[j]) is None:
                raise InputError(self.urdf_path, f"joint {full.names[j]!r}",
                                 "a revolute or prismatic joint with limits (continuous and multi-DOF "
                                 "joints cannot be driven from keyframes)")
        locked = [j for j in candidates if j not in driven]
        q_ref = np.clip(pin.neutral(full), full.lowerPositionLimit, full.upperPositionLimit)
        for name, (master, multiplier, offset) in mimics.items():
            # Pinocchio does not couple a mimic joint: right only when both are locked where the
            # mimic relation holds (a gripper's fingers)
            if not (full.existJointName(name) and full.existJointName(master)):
                continue                      # a fixed joint has nothing to couple
            j, m = full.getJointId(name), full.getJointId(master)
            if j in driven or m in driven or abs(
                    q_ref[full.idx_qs[j]] - (multiplier * q_ref[full.idx_qs[m]] + offset)) > MIMIC_TOL:
                raise InputError(self.urdf_path, f"joint {name!r}", f"no <mimic> of {master!r} (mimic joints are "
                                 "not honoured: only a locked joint may mimic a locked one)")
        if locked:
            full = pin.buildReducedModel(full, locked, q_ref)
        self.model = full
        self.data = self.model.createData()
        arm = range(2, self.model.njoints)
        self.joint_names: tuple[str, ...] = tuple(self.model.names[j] for j in arm)
        # every joint left in the model is a driven one, whose kind was checked not None above
        self.joint_kinds = cast("tuple[str, ...]", tuple(_joint_kind(self.model.joints[j]) for j in arm))
        self.n = len(self.joint_names)
        self.lower = np.array(self.model.lowerPositionLimit[BASE_DOF:])
        self.upper = np.array(self.model.upperPositionLimit[BASE_DOF:])
        self.velocity_limit = np.array(self.model.velocityLimit[BASE_DOF:])
        # keyframe columns follow the order given in the campaign; the model orders by tree
        order = [self.joint_names.index(full_name) for full_name in
                 (joints if joints else self.joint_names)]
        self.column_order = np.array(order, dtype=int)

        self.interfaces = interfaces
        self.frame_ids: list[int] = []
        for itf in interfaces:
            if not self.model.existFrame(itf.link):
                links = [f.name for f in self.model.frames if f.type == pin.FrameType.BODY]
                raise InputError(self.urdf_path, f"link {itf.link!r}",
                                 f"a link of this URDF for interface of unit {itf.unit} "
                                 f"(links: {', '.join(links)})")
            parent = self.model.frames[self.model.getFrameId(itf.link)]
            placement = parent.placement * pin.SE3(np.eye(3), np.asarray(itf.offset_m, dtype=float))
            frame = pin.Frame(f"gravcomp_sp{itf.unit}", parent.parentJoint,
                              self.model.getFrameId(itf.link), placement, pin.FrameType.OP_FRAME)
            self.frame_ids.append(self.model.addFrame(frame))
        self.data = self.model.createData()

    # ------------------------------------------------------------------ coordinates

    def arm_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) joint limits, each (n,), in the keyframes' column order [rad or m]."""
        return self.lower[self.column_order], self.upper[self.column_order]

    def column_kinds(self) -> list[str]:
        """Joint kinds in the keyframes' column order."""
        return [self.joint_kinds[i] for i in self.column_order]

    def column_names(self) -> list[str]:
        """URDF joint names in the keyframes' column order."""
        return [self.joint_names[i] for i in self.column_order]

    def base_in_frame_a(self, base: np.ndarray) -> np.ndarray:
        """Keyframe base coordinates (…, 3) relative to the mount → (…, 3) in frame A."""
        offset = np.array([self.mount.x_m, self.mount.z_m, self.mount.yaw_rad])
        return np.asarray(base, dtype=float) + offset

    def full_coordinates(self, q_columns: np.ndarray, base_a: np.ndarray) -> np.ndarray:
        """(N, n) joints in column order and (N, 3) base in A → (N, 3 + n) ``q_full``."""
        q_columns = np.atleast_2d(q_columns)
        q_model = np.empty_like(q_columns)
        q_model[:, self.column_order] = q_columns
        return np.hstack([np.atleast_2d(base_a), q_model])

    # ------------------------------------------------------------------ kinematics

    def interface_states(self, q_full: np.ndarray, v_full: np.ndarray,
                         progress: Callable[[int, int], None] | None = None) -> InterfaceStates:
        """Interface positions and velocities in A for N samples.

        Args:
            q_full: (N, 3 + n) generalized coordinates (see :meth:`full_coordinates`).
            v_full: (N, 3 + n) their time derivatives (base rates in A, then joint rates).
            progress: optional callable ``progress(done, total)``.

        Batched over the samples (:func:`gravcomp.pipeline.batched_kinematics.interface_motion`:
        the same as :meth:`interface_states_pinocchio` to rounding, in a fifth of the time), or
        sample by sample with Pinocchio where a joint is of a kind the batched form does not know.
        """
        from gravcomp.pipeline.batched_kinematics import interface_motion

        states = interface_motion(self, q_full, v_full)
        if states is None:
            return self.interface_states_pinocchio(q_full, v_full, progress)
        if progress is not None:
            progress(len(states.position), len(states.position))
        return states

    def interface_states_pinocchio(self, q_full: np.ndarray, v_full: np.ndarray,
                                   progress: Callable[[int, int], None] | None = None) -> InterfaceStates:
        """:meth:`interface_states` sample by sample with Pinocchio: velocities are the frames'
        ``J(q) v`` (``getFrameVelocity(..., LOCAL_WORLD_ALIGNED)`` after ``forwardKinematics(q, v)``:
        the same as ``getFrameJacobian(...)[:3] @ v`` to 3e-16 m/s on the default campaign, in half
        the time, since no Jacobian is formed)."""
        model, data = self.model, self.data
        n_samples = q_full.shape[0]
        fids = self.frame_ids
        position = np.empty((n_samples, len(fids), 3))
        velocity = np.empty((n_samples, len(fids), 3))
        step = max(1, n_samples // 100)
        forward, placement, frame_velocity = pin.forwardKinematics, pin.updateFramePlacement, pin.getFrameVelocity
        for k in range(n_samples):
            forward(model, data, q_full[k], v_full[k])
            for i, fid in enumerate(fids):
                position[k, i] = placement(model, data, fid).translation
                velocity[k, i] = frame_velocity(model, data, fid, _LWA).linear
            if progress is not None and k % step == 0:
                progress(k, n_samples)
        return InterfaceStates(position=position, velocity=velocity)

    def interface_rates(self, q_full: np.ndarray, v_full: np.ndarray,
                        a_full: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Interface velocities and classical accelerations in A for N samples.

        Args: (N, 3 + n) positions, velocities and accelerations of the generalized coordinates.
        Returns: velocity (N, U, 3) [m/s] and acceleration (N, U, 3) [m/s²],
        ``[sample, interface, xyz]``, from Pinocchio's frame velocity and classical acceleration.
        """
        model, data = self.model, self.data
        velocity = np.empty((len(q_full), len(self.frame_ids), 3))
        acceleration = np.empty((len(q_full), len(self.frame_ids), 3))
        for k in range(len(q_full)):
            pin.forwardKinematics(model, data, q_full[k], v_full[k], a_full[k])
            for i, fid in enumerate(self.frame_ids):
                velocity[k, i] = pin.getFrameVelocity(model, data, fid, _LWA).linear
                acceleration[k, i] = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).linear
        return velocity, acceleration

    def interface_jacobians(self, q_full: np.ndarray) -> np.ndarray:
        """(U, 3, 3 + n) translational Jacobians of the interfaces in A at one configuration."""
        pin.computeJointJacobians(self.model, self.data, q_full)
        pin.updateFramePlacements(self.model, self.data)
        return np.stack([pin.getFrameJacobian(self.model, self.data, fid, _LWA)[:3]
                         for fid in self.frame_ids])

    def interface_accelerations(self, q_full: np.ndarray, v_full: np.ndarray,
                                a_full: np.ndarray) -> np.ndarray:
        """(U, 3) classical accelerations ``J a + J̇ v`` of the interfaces in A [m/s²]."""
        pin.forwardKinematics(self.model, self.data, q_full, v_full, a_full)
        return np.stack([pin.getFrameClassicalAcceleration(self.model, self.data, fid, _LWA).linear
                         for fid in self.frame_ids])
