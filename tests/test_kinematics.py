"""Interface kinematics: Pinocchio against hand-computed poses, against yourdfpy, and Jacobians
against central differences."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yourdfpy
from hypothesis import given, settings
from hypothesis import strategies as st

from gravcomp.pipeline.campaign import Interface, Mount
from gravcomp.pipeline.errors import InputError
from gravcomp.pipeline.kinematics import ArmModel
from tests.conftest import panda_urdf

POSITION_TOL_M = 1e-9
"""Agreement of two exact FK implementations [m]."""

FD_STEP_S = 1e-6
"""Central-difference step [s]."""

FD_TOL_M_S = 1e-6
"""Agreement of Jacobian velocities and central differences [m/s]."""

VELOCITY_TOL_M_S = 1e-9
"""Agreement of two exact velocity implementations [m/s]."""

# zero offsets of the default arm (urdf/README.md): joint angle + offset = 0 aligns every link
OFFSETS_DEG = np.array([75.0, 55.0, 240.0, 300.0, 130.0, 0.0, 0.0])
AXIS_SIGN = np.array([-1.0, -1.0, 1.0, 1.0, -1.0])  # J1..J5 about ∓y
LINKS_M = np.array([0.30, 0.55, 1.30, 1.30, 0.48])


def rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def planar_interfaces(q_deg: np.ndarray, base_xz: tuple[float, float], yaw_rad: float) -> np.ndarray:
    """Hand model of the default arm: J1–J5 turn about the vertical, links along their x.

    Returns (3, 3) positions of sp1, sp3, sp5 in frame A. Heading φ accumulates
    ``sign · (q + offset)``; a link of length L along x adds ``L (cos φ, 0, −sin φ)``.
    """
    heading = np.cumsum(AXIS_SIGN * np.radians(q_deg[:5] + OFFSETS_DEG[:5]))
    steps = [LINKS_M[i] * np.array([math.cos(heading[i]), 0.0, -math.sin(heading[i])]) for i in range(5)]
    joint3 = steps[0] + steps[1]
    sp1 = joint3 + 0.65 / 1.30 * steps[2]
    sp3 = joint3 + steps[2] + 0.65 / 1.30 * steps[3]
    sp5 = joint3 + steps[2] + steps[3] + steps[4]
    rot = rot_y(yaw_rad)
    origin = np.array([base_xz[0], 0.0, base_xz[1]])
    return np.stack([origin + rot @ p for p in (sp1, sp3, sp5)])


def test_aligned_pose_by_hand(model: ArmModel) -> None:
    # every joint at minus its offset: the arm is a straight line along base x, yawed 20° in A
    q = -np.radians(OFFSETS_DEG)
    pos = model.interface_states(model.full_coordinates(q[None], model.base_in_frame_a(np.zeros((1, 3)))),
                                 np.zeros((1, 10))).position[0]
    c, s = math.cos(math.radians(20)), math.sin(math.radians(20))
    for i, reach in enumerate((1.50, 2.80, 3.93)):  # 0.30+0.55+0.65, +0.65+0.65, +1.30−0.65+0.48
        np.testing.assert_allclose(pos[i], [reach * c, 0.0, -reach * s], atol=POSITION_TOL_M)


def test_table2_first_row_by_hand(model: ArmModel) -> None:
    q_deg = np.array([0, 0, 90, 180, -30, -90, 0], dtype=float)
    base = np.array([[0.0, 0.0, 0.0]])
    pos = model.interface_states(model.full_coordinates(np.radians(q_deg)[None], model.base_in_frame_a(base)),
                                 np.zeros((1, 10))).position[0]
    np.testing.assert_allclose(pos, planar_interfaces(q_deg, (0.0, 0.0), math.radians(20)),
                               atol=POSITION_TOL_M)


angles = st.lists(st.floats(-180, 180), min_size=7, max_size=7)


@settings(max_examples=60, deadline=None)
@given(q=angles, bx=st.floats(-2, 2), bz=st.floats(-2, 2), yaw=st.floats(-4, 4))
def test_random_poses_against_hand_model(model: ArmModel, q: list[float], bx: float, bz: float,
                                         yaw: float) -> None:
    q_deg = np.array(q)
    base = np.array([[bx, bz, yaw]])
    pos = model.interface_states(model.full_coordinates(np.radians(q_deg)[None], model.base_in_frame_a(base)),
                                 np.zeros((1, 10))).position[0]
    expected = planar_interfaces(q_deg, (bx, bz), yaw + math.radians(20))
    np.testing.assert_allclose(pos, expected, atol=POSITION_TOL_M)


def yourdfpy_interfaces(urdf: Path, joint_names: list[str], q: np.ndarray, base_a: np.ndarray,
                        interfaces: tuple[Interface, ...], mount_y: float = 0.0,
                        tilt: np.ndarray | None = None) -> np.ndarray:
    """Interface positions in A from yourdfpy's FK of the same URDF, base pose applied by hand
    (``tilt`` (3, 3): the mount's fixed rotation after the yaw, None: none)."""
    robot = yourdfpy.URDF.load(str(urdf), load_meshes=False, load_collision_meshes=False)
    robot.update_cfg(dict(zip(joint_names, q, strict=True)))
    out = []
    for itf in interfaces:
        t = robot.get_transform(frame_to=itf.link, frame_from=robot.base_link)
        p_base = t[:3, :3] @ np.asarray(itf.offset_m) + t[:3, 3]
        turned = p_base if tilt is None else tilt @ p_base
        out.append(np.array([base_a[0], mount_y, base_a[1]]) + rot_y(base_a[2]) @ turned)
    return np.stack(out)


def test_default_arm_against_yourdfpy(model: ArmModel, campaign) -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(model.lower, model.upper)
        base_a = rng.uniform(-2, 2, size=3)
        pos = model.interface_states(model.full_coordinates(q[None], base_a[None]), np.zeros((1, 10))).position[0]
        expected = yourdfpy_interfaces(campaign.urdf_path, model.column_names(), q, base_a, campaign.interfaces)
        np.testing.assert_allclose(pos, expected, atol=POSITION_TOL_M)


PANDA_INTERFACES = (Interface(1, "panda_link3", (0.0, 0.0, 0.1)),
                    Interface(3, "panda_link5", (0.0, 0.05, -0.1)),
                    Interface(5, "panda_link7", (0.02, 0.0, 0.1)))
PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))


@pytest.fixture(scope="module")
def panda() -> ArmModel:
    return ArmModel(panda_urdf(), PANDA_INTERFACES, Mount(x_m=0.5, y_m=1.2, z_m=-0.3, yaw_rad=0.4),
                    PANDA_JOINTS)


def test_panda_locks_fingers_and_matches_yourdfpy(panda: ArmModel) -> None:
    assert panda.joint_names == PANDA_JOINTS  # finger joints locked out of the model
    assert panda.model.nq == 3 + 7
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(panda.lower, panda.upper)
        base = rng.uniform(-1, 1, size=3)
        base_a = panda.base_in_frame_a(base)
        pos = panda.interface_states(panda.full_coordinates(q[None], base_a[None]), np.zeros((1, 10))).position[0]
        expected = yourdfpy_interfaces(panda_urdf(), list(PANDA_JOINTS), q, base_a, PANDA_INTERFACES, mount_y=1.2)
        np.testing.assert_allclose(pos, expected, atol=POSITION_TOL_M)


UPRIGHT = Mount(x_m=0.5, y_m=1.2, z_m=-0.3, yaw_rad=0.4, up_axis="z")
"""The Panda as ROS draws it, z up, mounted upright on the y-up rig."""


def test_a_z_up_arm_stands_upright_and_tilts_as_its_mount_says() -> None:
    """``up_axis = "z"``: the Panda's joint1 (about its URDF z) turns about A's vertical, so no
    interface changes height with it (on its side, as without ``up_axis``, they move by up to
    0.2 m); roll and pitch on top agree with yourdfpy's FK turned by scipy's rotation of the same
    angles (x then z, after the URDF's z is turned onto y)."""
    from scipy.spatial.transform import Rotation

    upright = ArmModel(panda_urdf(), PANDA_INTERFACES, UPRIGHT, PANDA_JOINTS)
    lying = ArmModel(panda_urdf(), PANDA_INTERFACES, Mount(x_m=0.5, y_m=1.2, z_m=-0.3, yaw_rad=0.4), PANDA_JOINTS)
    rng = np.random.default_rng(11)
    q = np.tile(rng.uniform(upright.lower, upright.upper), (9, 1))
    q[:, 0] = np.linspace(upright.lower[0], upright.upper[0], 9)                  # joint1 alone turns
    base = np.tile(upright.base_in_frame_a(np.zeros(3)), (9, 1))
    heights = [arm.interface_states(arm.full_coordinates(q, base), np.zeros((9, 10))).position[:, :, 1]
               for arm in (upright, lying)]
    assert np.ptp(heights[0], axis=0).max() < POSITION_TOL_M
    assert np.ptp(heights[1], axis=0).max() > 0.1
    roll, pitch = 0.3, -0.2
    tilted = ArmModel(panda_urdf(), PANDA_INTERFACES, Mount(x_m=0.5, y_m=1.2, z_m=-0.3, yaw_rad=0.4, roll_rad=roll,
                                                            pitch_rad=pitch, up_axis="z"), PANDA_JOINTS)
    tilt = Rotation.from_euler("xz", [-math.pi / 2 + roll, pitch], degrees=False).as_matrix()   # extrinsic x, then z
    for _ in range(10):
        qk = rng.uniform(tilted.lower, tilted.upper)
        base_a = tilted.base_in_frame_a(rng.uniform(-1, 1, size=3))
        pos = tilted.interface_states(tilted.full_coordinates(qk[None], base_a[None]), np.zeros((1, 10))).position[0]
        expected = yourdfpy_interfaces(panda_urdf(), list(PANDA_JOINTS), qk, base_a, PANDA_INTERFACES, mount_y=1.2,
                                       tilt=tilt)
        np.testing.assert_allclose(pos, expected, atol=POSITION_TOL_M)


@pytest.mark.parametrize("arm", ["default", "panda"])
def test_interface_velocity_matches_central_differences_and_jacobians(arm: str, model: ArmModel,
                                                                     panda: ArmModel) -> None:
    m = model if arm == "default" else panda
    rng = np.random.default_rng(11)
    for _ in range(10):
        q0 = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(m.lower, m.upper) * 0.9])
        v = rng.uniform(-1, 1, q0.size)
        states = m.interface_states(np.stack([q0 - FD_STEP_S * v, q0, q0 + FD_STEP_S * v]),
                                    np.stack([v, v, v]))
        fd = (states.position[2] - states.position[0]) / (2 * FD_STEP_S)
        np.testing.assert_allclose(states.velocity[1], fd, atol=FD_TOL_M_S)
        # the accelerations path of Pinocchio agrees with the Jacobian path on velocity
        vel, _ = m.interface_rates(q0[None], v[None], np.zeros((1, q0.size)))
        np.testing.assert_allclose(vel[0], states.velocity[1], atol=POSITION_TOL_M)
        # and the frame Jacobians' J(q) v (interface_states takes the frames' velocities instead)
        np.testing.assert_allclose(m.interface_jacobians(q0) @ v, states.velocity[1], atol=POSITION_TOL_M)


@pytest.mark.parametrize("arm", ["default", "panda"])
def test_batched_interface_states_are_pinocchio_s(arm: str, model: ArmModel, panda: ArmModel,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """The batched positions and velocities (three chunks and a part) against Pinocchio's, sample by
    sample, at random configurations and rates (the base's composite joint and unaligned axes too)."""
    from gravcomp.pipeline import batched_kinematics

    m = model if arm == "default" else panda
    monkeypatch.setattr(batched_kinematics, "CHUNK_SAMPLES", 64)
    rng = np.random.default_rng(5)
    K = 3 * 64 + 17
    q = np.column_stack([rng.uniform(-2, 2, (K, 3)), rng.uniform(m.lower, m.upper, (K, len(m.lower)))])
    v = rng.uniform(-1, 1, q.shape)
    assert batched_kinematics.interface_motion(m, q, v) is not None
    batched, sampled = m.interface_states(q, v), m.interface_states_pinocchio(q, v)
    np.testing.assert_allclose(batched.position, sampled.position, rtol=0, atol=POSITION_TOL_M)
    np.testing.assert_allclose(batched.velocity, sampled.velocity, rtol=0, atol=VELOCITY_TOL_M_S)


def test_batched_kinematics_of_every_part_kind_is_pinocchio_s() -> None:
    """A synthetic model with every kind of part the batched form knows, at random placements: a
    composite root (unaligned prismatic, unaligned revolute, PY, RX), an unaligned prismatic and an
    RZ joint on it, a branch (RY), interfaces on each branch and on the root; positions and
    velocities against Pinocchio's frames at random q and v."""
    import types

    import pinocchio as pin

    from gravcomp.pipeline.batched_kinematics import interface_motion

    rng = np.random.default_rng(0)

    def placement() -> pin.SE3:
        return pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))

    m = pin.Model()
    root = pin.JointModelComposite()
    root.addJoint(pin.JointModelPrismaticUnaligned(np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)), placement())
    root.addJoint(pin.JointModelRevoluteUnaligned(np.array([0.3, -1.0, 0.5]) / np.linalg.norm([0.3, -1.0, 0.5])),
                  placement())
    root.addJoint(pin.JointModelPY(), placement())
    root.addJoint(pin.JointModelRX(), placement())
    j1 = m.addJoint(0, root, placement(), "root")
    j2 = m.addJoint(j1, pin.JointModelPrismaticUnaligned(np.array([0.0, 0.6, 0.8])), placement(), "slide")
    j3 = m.addJoint(j2, pin.JointModelRZ(), placement(), "turn")
    j4 = m.addJoint(j1, pin.JointModelRY(), placement(), "branch")
    frames = [m.addFrame(pin.Frame(f"f{i}", j, 0, placement(), pin.FrameType.OP_FRAME))
              for i, j in enumerate((j3, j4, j1))]
    data = m.createData()
    arm = types.SimpleNamespace(model=m, frame_ids=frames)
    q, v = rng.normal(size=(50, m.nq)), rng.normal(size=(50, m.nv))
    states = interface_motion(arm, q, v)   # type: ignore[arg-type]
    assert states is not None
    for k in range(len(q)):
        pin.forwardKinematics(m, data, q[k], v[k])
        pin.updateFramePlacements(m, data)
        for i, fid in enumerate(frames):
            np.testing.assert_allclose(states.position[k, i], data.oMf[fid].translation, rtol=0, atol=POSITION_TOL_M)
            frame_velocity = pin.getFrameVelocity(m, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear
            np.testing.assert_allclose(states.velocity[k, i], frame_velocity, rtol=0, atol=VELOCITY_TOL_M_S)


def test_missing_interface_link_is_bad_input(campaign) -> None:
    bad = (Interface(1, "sp1"), Interface(3, "no_such_link"), Interface(5, "sp5"))
    with pytest.raises(InputError, match="no_such_link"):
        ArmModel(campaign.urdf_path, bad, campaign.mount)


def test_unparsable_urdf_is_bad_input(tmp_path: Path, campaign) -> None:
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(InputError, match=r"broken\.urdf"):
        ArmModel(broken, campaign.interfaces, campaign.mount)
