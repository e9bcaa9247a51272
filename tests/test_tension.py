"""The static loads and the tension plan, each against an answer computed another way: the batched
kinematics against Pinocchio's own, the moments against Pinocchio's RNEA with external forces,
the gravity moment against yourdfpy's masses and frames, the base's force against the weight, and
the bounded least squares against scipy's ``lsq_linear``."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

from gravcomp.pipeline.campaign import Cables, Mount, load_campaign
from gravcomp.pipeline.kinematics import ArmModel
from gravcomp.pipeline.reference import build_reference, campaign_model
from gravcomp.pipeline.statics import _joint_torques_pinocchio, joint_torques, static_loads, static_loads_pinocchio
from gravcomp.pipeline.tension import TIE_BREAK, bounded_least_squares, plan_tensions
from tests.conftest import panda_urdf
from tests.test_kinematics import PANDA_INTERFACES, PANDA_JOINTS

G = 9.81
"""Gravity in these tests [m/s²]."""

MOMENT_TOL_NM = 1e-9
"""Agreement of two exact computations of a moment [N·m] (moments of order 1e3 N·m)."""

TENSION_TOL_N = 1e-6
"""Agreement of two solvers' tensions [N] (lsq_linear's own tolerance is 1e-10 relative)."""

LIMITS = Cables(tension_min_N=20.0, tension_max_N=1500.0, tension_rate_max_N_s=500.0)


@pytest.fixture(scope="module")
def tilted() -> ArmModel:
    """The Panda upright (z up) on the rig, its base tilted by a roll and a pitch."""
    mount = Mount(x_m=0.5, y_m=1.2, z_m=-0.3, yaw_rad=0.4, roll_rad=0.3, pitch_rad=-0.2, up_axis="z")
    return ArmModel(panda_urdf(), PANDA_INTERFACES, mount, PANDA_JOINTS)


@pytest.fixture(scope="module")
def panda() -> ArmModel:
    return ArmModel(panda_urdf(), PANDA_INTERFACES, Mount(x_m=0.5, y_m=1.2, z_m=-0.3, yaw_rad=0.4), PANDA_JOINTS)


def _configurations(arm: ArmModel, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.uniform(arm.lower, arm.upper, size=(n, arm.n))
    return arm.full_coordinates(q, rng.uniform(-2.0, 2.0, size=(n, 3)))


@pytest.mark.parametrize("which", ["default", "panda", "tilted"])
def test_the_batched_kinematics_equal_pinocchios(model, panda, tilted, which: str) -> None:
    """The batched forward kinematics (the default arm's unaligned and aligned revolute joints; the
    Panda's inertial frames off its joints; upright and tilted) gives the moments Pinocchio's own
    kinematics give."""
    arm = {"default": model, "panda": panda, "tilted": tilted}[which]
    q = _configurations(arm, 40, seed=3)
    fast, slow = static_loads(arm, q, G), static_loads_pinocchio(arm, q, G)
    np.testing.assert_allclose(fast.gravity_Nm, slow.gravity_Nm, atol=MOMENT_TOL_NM)
    np.testing.assert_allclose(fast.per_tension_m, slow.per_tension_m, atol=MOMENT_TOL_NM)
    assert fast.weight_N == pytest.approx(slow.weight_N)


@pytest.mark.parametrize("which", ["default", "panda"])
def test_the_joint_torques_of_interface_forces_are_the_jacobians_transposed(model, panda, which: str) -> None:
    """The torque each joint feels about its axis from horizontal forces at the interfaces (the
    tilted cables of a tracking error) equals ``Σ_i J_iᵀ f_i`` with Pinocchio's frame Jacobians."""
    arm = model if which == "default" else panda
    q = _configurations(arm, 30, seed=9)
    f = np.random.default_rng(10).normal(size=(30, 3, 3))
    f[:, :, 1] = 0.0
    np.testing.assert_allclose(joint_torques(arm, q, f), _joint_torques_pinocchio(arm, q, f), atol=MOMENT_TOL_NM)


def _rnea(arm: ArmModel, q: np.ndarray, tension_N: np.ndarray) -> tuple[np.ndarray, float]:
    """Pinocchio's RNEA at rest, gravity along −y of A, each cable's upward force at its interface
    frame: the moment each arm joint transmits (in A, about its origin) and the base's vertical
    force."""
    model = arm.model.copy()
    model.gravity = pin.Motion(np.array([0.0, -G, 0.0]), np.zeros(3))
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    fext = pin.StdVec_Force()
    for _ in range(model.njoints):
        fext.append(pin.Force.Zero())
    for fid, F in zip(arm.frame_ids, tension_N, strict=True):
        frame = model.frames[fid]
        world = pin.Force(np.array([0.0, F, 0.0]), np.zeros(3))                    # at the interface, in A's axes
        at_interface = pin.SE3(np.eye(3), data.oMf[fid].translation)
        local = data.oMi[frame.parentJoint].actInv(at_interface.act(world))           # in the joint's frame
        fext[frame.parentJoint] = fext[frame.parentJoint] + local
    pin.rnea(model, data, q, np.zeros(model.nv), np.zeros(model.nv), fext)
    moments = np.stack([data.oMi[j].rotation @ data.f[j].angular for j in range(2, model.njoints)])
    base = data.oMi[1].rotation @ data.f[1].linear
    return moments, float(base[1])


@pytest.mark.parametrize("which", ["default", "panda", "tilted"])
def test_the_moments_are_pinocchios_rnea_with_external_forces(model, panda, tilted, which: str) -> None:
    """At rest the wrench each joint transmits is minus its subtree's loads: RNEA's ``data.f``
    (rotated to A) is −M(F), with zero tensions (gravity alone) and with random tensions (the cable
    terms); and the base's vertical force balances the weight, ``m g − Σ F``."""
    arm = {"default": model, "panda": panda, "tilted": tilted}[which]
    q = _configurations(arm, 12, seed=5)
    loads = static_loads(arm, q, G)
    rng = np.random.default_rng(6)
    for k in range(len(q)):
        for F in (np.zeros(3), rng.uniform(0.0, 600.0, 3)):
            moments, base = _rnea(arm, q[k], F)
            np.testing.assert_allclose(moments, -loads.moments(np.tile(F, (len(q), 1)))[k], atol=MOMENT_TOL_NM * 10)
            assert base == pytest.approx(loads.weight_N - F.sum(), abs=MOMENT_TOL_NM * 10)


def test_the_gravity_moment_is_yourdfpys_masses_and_frames(model, campaign) -> None:
    """Joint 1's moment under gravity from yourdfpy's link frames and inertials (URDF parsed by
    another library; the base at A's origin): Σ_b m_b (c_b − o_1) × g over the links it carries."""
    robot = yourdfpy.URDF.load(str(campaign.urdf_path), load_meshes=False, load_collision_meshes=False)
    rng = np.random.default_rng(8)
    names = model.column_names()
    joint1 = robot.joint_map[names[0]]
    carried = [link for link in robot.link_map if link != robot.base_link and link != joint1.parent]
    for _ in range(5):
        q = rng.uniform(model.lower, model.upper)
        robot.update_cfg(dict(zip(names, q, strict=True)))
        origin = robot.get_transform(frame_to=joint1.child, frame_from=robot.base_link)[:3, 3]
        moment = np.zeros(3)
        mass = 0.0
        for name in carried:
            link = robot.link_map[name]
            if link.inertial is None:
                continue
            T = robot.get_transform(frame_to=name, frame_from=robot.base_link)
            c = T[:3, :3] @ link.inertial.origin[:3, 3] + T[:3, 3]
            moment += np.cross(c - origin, link.inertial.mass * np.array([0.0, -G, 0.0]))
            mass += link.inertial.mass
        loads = static_loads(model, model.full_coordinates(q[None], np.zeros((1, 3))), G)
        np.testing.assert_allclose(loads.gravity_Nm[0, 0], moment, atol=MOMENT_TOL_NM * 1e3)
    total = sum(link.inertial.mass for link in robot.link_map.values() if link.inertial is not None)
    assert loads.weight_N == pytest.approx(total * G)


@given(U=st.integers(1, 4), seed=st.integers(0, 2**31), lo=st.floats(0.0, 50.0), span=st.floats(1.0, 800.0))
@settings(max_examples=60, deadline=None)
def test_the_bounded_least_squares_is_lsq_linears(U: int, seed: int, lo: float, span: float) -> None:
    """On random least-squares problems (rows 2–14, some rank-deficient), the face enumeration finds
    the tensions scipy's bounded least squares finds."""
    rng = np.random.default_rng(seed)
    K = 5
    rows = int(rng.integers(2, 15))
    A = rng.normal(size=(K, rows, U)) * rng.uniform(0.1, 2.0)
    if rng.random() < 0.2:
        A[:, :, -1] = A[:, :, 0]                       # two cables with the same lever arms
    b = rng.normal(size=(K, rows)) * 300.0
    F = bounded_least_squares(np.einsum("kra,krb->kab", A, A), np.einsum("kra,kr->ka", A, b), lo, lo + span)
    for k in range(K):
        ref = lsq_linear(A[k], b[k], bounds=(lo, lo + span), method="bvls", tol=1e-12)
        cost, ref_cost = (np.sum((A[k] @ x - b[k]) ** 2) for x in (F[k], ref.x))
        assert cost <= ref_cost + 1e-9 * max(1.0, ref_cost)         # the same optimum (ties: any minimiser)
        assert np.all(F[k] >= lo) and np.all(F[k] <= lo + span)


def test_the_default_campaign_plan(model, campaign, reference) -> None:
    """On the default campaign: the tensions stay within their limits and equal lsq_linear's on the
    same matrix at sampled instants; the largest residual moment is at most 5 % of the largest
    without the cables (3.7 % measured; at the first pose 56 N·m against 1604 N·m at joint 1); the
    cables carry about two thirds of the weight, the base the rest."""
    q = model.full_coordinates(reference.q, model.base_in_frame_a(reference.base))
    loads = static_loads(model, q, G)
    plan = plan_tensions(loads, reference.t_s, (1, 3, 5), LIMITS)
    assert np.all(plan.tension_N >= LIMITS.tension_min_N) and np.all(plan.tension_N <= LIMITS.tension_max_N)
    for k in np.linspace(0, len(q) - 1, 25).astype(int):
        A = loads.per_tension_m[k].reshape(-1, 3)
        tie = np.sqrt(TIE_BREAK * np.sum(A ** 2) / 3) * np.eye(3)                # the plan's ε‖F‖² as rows
        ref = lsq_linear(np.vstack([A, tie]), np.concatenate([-loads.gravity_Nm[k].reshape(-1), np.zeros(3)]),
                         bounds=(20.0, 1500.0), method="bvls", tol=1e-12)
        np.testing.assert_allclose(plan.tension_N[k], ref.x, atol=TENSION_TOL_N)
    assert plan.residual_Nm.max() <= 0.05 * plan.gravity_Nm.max()
    assert plan.gravity_Nm[0, 0] == pytest.approx(1604.2, abs=0.1)
    assert plan.residual_Nm[0].max() == pytest.approx(56.2, abs=0.1)
    share = plan.tension_N.sum(axis=1) / plan.weight_N
    assert share.min() > 0.6 and share.max() < 0.8
    assert plan.windows() == []


FIVE_POINT = Path(__file__).resolve().parents[1] / "examples" / "five_point" / "campaign.toml"

SAME_MOMENT_NM = 1e-6
"""A moment this small is round-off on moments of order 1e3 N·m [N·m]."""

SPLIT_TOL_N = 0.1
"""The least-norm split along a direction of zero cost, to round-off [N]: there the plan's tension
is ``(h·n̂) / ε`` with ``h·n̂`` the ~1e-15 relative round-off of ``Aᵀb·n̂`` (0.027 N measured; the
untied plan's split is off by up to hundreds of N)."""


def test_five_cables_whose_moments_do_not_fix_them_are_planned_smoothly() -> None:
    """The five-point example: the combination (−1, 2, −4, 3, 0) of its tensions changes no joint's
    moment at any sample (two vertical forces per boom: a zero wrench on link3, a force through
    joint4 on link4; the geometry of the campaign's offsets), so the moments alone do not fix the
    plan. The tie-broken plan keeps within the rate limit (it jumped at 25 kN/s without), its
    moments are the untied optimum's (the bound), and its split along the combination is the least
    loaded one (F·n = 0, the least-norm condition along a direction of zero cost)."""
    campaign = load_campaign(FIVE_POINT)
    arm = campaign_model(campaign)
    reference = build_reference(campaign)
    loads = static_loads(arm, arm.full_coordinates(reference.q, reference.base), campaign.rig.gravity_m_s2)
    n = np.array([-1.0, 2.0, -4.0, 3.0, 0.0])
    assert np.abs(loads.per_tension_m @ n).max() < SAME_MOMENT_NM
    plan = plan_tensions(loads, reference.t_s, reference.units, campaign.rig.cables)
    bound = plan_tensions(loads, reference.t_s, reference.units, campaign.rig.cables, tie_break=0.0)
    assert np.abs(plan.rate_N_s).max() <= 0.1 * campaign.rig.cables.tension_rate_max_N_s
    assert plan.windows() == []
    cost, least = (np.sqrt(np.sum(p.residual_Nm ** 2, axis=1)) for p in (plan, bound))
    np.testing.assert_allclose(cost, least, atol=SAME_MOMENT_NM)
    lo, hi = campaign.rig.cables.tension_min_N, campaign.rig.cables.tension_max_N
    interior = np.all((plan.tension_N > lo + 1.0) & (plan.tension_N < hi - 1.0), axis=1)
    assert interior.mean() > 0.4                          # where no bound binds: least norm along n
    assert np.abs(plan.tension_N[interior] @ n).max() / np.linalg.norm(n) < SPLIT_TOL_N


def test_the_check_reports_the_gravity_compensation(campaign_copy, tmp_path, capsys) -> None:
    """``gravcomp check`` on the default campaign: its report's gravity section (tensions within
    their limits, the base's share, each joint's residual moment) and its two figures; FEASIBLE."""
    from gravcomp.cli import main

    out = tmp_path / "check"
    assert main(["check", str(campaign_copy), "-o", str(out)]) == 0
    data = json.loads((out / "report.json").read_text())
    g = data["gravity"]
    assert data["feasible"] and data["collision_feasible"] and data["gravity_unavailable"] is None
    assert g["windows"] == [] and g["residual_share"] <= 0.05
    assert all(20.0 <= t["min"] <= t["max"] <= 1500.0 for t in g["tension_N"].values())
    assert g["joints"]["joint1"]["without_cables_max_Nm"] == pytest.approx(1974.1, abs=0.1)
    assert 0.6 < g["cable_share"]["min"] < g["cable_share"]["max"] < 0.8
    assert g["base_force_N"]["min"] == pytest.approx(g["weight_N"] * (1 - g["cable_share"]["max"]))
    text = (out / "report.md").read_text()
    assert "## Gravity compensation" in text and "Every tension within its limits" in text
    assert (out / "tensions.png").stat().st_size > 0 and (out / "joint_moments.png").stat().st_size > 0


def test_a_tension_beyond_its_limits_makes_the_check_not_feasible(campaign_copy, tmp_path, capsys) -> None:
    """Cables rated 400 N (the plan needs 518 N of unit 1) and a rate limit of 10 N/s (the plan
    changes by up to 27 N/s): the tensions sit at their limit and change too fast in windows the
    report lists, and the check is NOT FEASIBLE (exit 1) though it is collision-free."""
    from gravcomp.cli import main
    from tests.conftest import replace_in

    replace_in(campaign_copy, "tension_max_N = 1500.0", "tension_max_N = 400.0")
    replace_in(campaign_copy, "tension_rate_max_N_s = 500.0", "tension_rate_max_N_s = 10.0")
    out = tmp_path / "check"
    assert main(["check", str(campaign_copy), "-o", str(out)]) == 1
    printed = capsys.readouterr().out
    assert printed.startswith("NOT FEASIBLE:") and "tension leaves its limits" in printed
    data = json.loads((out / "report.json").read_text())
    assert data["collision_feasible"] and not data["feasible"]
    windows = data["gravity"]["windows"]
    assert {w["why"] for w in windows} == {"at tension_max_N", "rate"}
    assert max(t["max"] for t in data["gravity"]["tension_N"].values()) == pytest.approx(400.0)
    assert all(w["worst"] > 10.0 for w in windows if w["why"] == "rate")


def test_a_urdf_without_inertias_gives_a_reference_without_tensions(campaign_copy, tmp_path, capsys) -> None:
    """The default arm's URDF with its <inertial> elements removed: the reference is written without
    the tension columns, with one warning line naming the URDF; the check says its gravity
    section is unavailable, and is FEASIBLE on its collisions."""
    from gravcomp.cli import main
    from gravcomp.pipeline.reference import reference_columns

    urdf = campaign_copy.parents[2] / "urdf" / "space_arm_7dof.urdf"
    urdf.write_text(re.sub(r"<inertial>.*?</inertial>", "", urdf.read_text(), flags=re.S))
    assert "<inertial>" not in urdf.read_text()
    ref = tmp_path / "ref.csv"
    assert main(["reference", str(campaign_copy), "-o", str(ref)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "space_arm_7dof.urdf" in err[0] and "no inertias" in err[0]
    assert ref.read_text().splitlines()[0].split(",") == reference_columns(7)
    out = tmp_path / "check"
    assert main(["check", str(campaign_copy), "-o", str(out)]) == 0
    data = json.loads((out / "report.json").read_text())
    assert data["gravity"] is None and "no inertias" in data["gravity_unavailable"]
    assert "Unavailable: the URDF's links have no inertias" in (out / "report.md").read_text()
    assert not (out / "tensions.png").exists()


def test_the_tilt_force_is_the_hand_computation() -> None:
    """The model notes' figure: a 1 mm tracking error under 300 N on a 3 m cable is a 0.1 N
    horizontal force, along the error; 2 mm in z under 450 N on 1.5 m is 0.6 N."""
    from gravcomp.mpc.disturbance import tilt_force

    f = tilt_force(np.array([300.0, 450.0]), np.array([[1e-3, 0.0], [0.0, -2e-3]]), np.array([3.0, 1.5]))
    np.testing.assert_allclose(f, [[0.1, 0.0], [0.0, -0.6]], rtol=1e-12)


def test_what_the_tracking_error_costs_the_arm(campaign, reference) -> None:
    """The first 5 s of the default campaign, the MPC alone and with a winch stuck from 1 to 3 s:
    each row's force is the planned tension times the true tracking error over the cable's length,
    the joint torques are Jᵀ f of those forces, the metrics carry both for every URDF joint and
    interface, and the stuck winch (a tilted cable) costs the arm more than tracking does."""
    from gravcomp.mpc.rehearsal import make_controller, rehearse_controller
    from gravcomp.mpc.sweep import window
    from gravcomp.mpc.workflow import check_any
    from gravcomp.pipeline.campaign import Fault

    short = window(reference, 0.0, 5.0)
    chk = check_any(campaign, short)
    runs = {}
    for name, faults in (("nominal", ()), ("stuck", (Fault("stuck-axis", 1.0, 3.0, axis="xa3"),))):
        runs[name] = rehearse_controller("mpc", make_controller("mpc", campaign, short, chk), campaign, short, chk,
                                         faults=faults)
    run = runs["stuck"]
    d, log = run.disturbance, run.log
    assert d is not None
    k = int(np.argmax(np.abs(log.error_x[:, 1])))
    L = campaign.rig.cables.height_m - short.position[k, 1, 1]
    assert d.force_N[k, 1, 0] == pytest.approx(short.tension_N[k, 1] * log.error_x[k, 1] / L, rel=1e-12)
    from gravcomp.pipeline.reference import campaign_model

    arm = campaign_model(campaign)
    f3 = np.zeros((1, 3, 3))
    f3[0, :, 0], f3[0, :, 2] = d.force_N[k, :, 0], d.force_N[k, :, 1]
    q = arm.full_coordinates(short.q[k:k + 1], short.base[k:k + 1])
    np.testing.assert_allclose(d.torque_Nm[k], _joint_torques_pinocchio(arm, q, f3)[0], atol=MOMENT_TOL_NM)
    for r in runs.values():
        m = r.metrics
        assert list(m.disturbance_torque_Nm) == [f"joint{j}" for j in range(1, 8)]
        assert list(m.tilt_force_N) == ["sp1", "sp3", "sp5"]
    stuck, nominal = runs["stuck"].metrics, runs["nominal"].metrics
    assert max(v.max for v in stuck.disturbance_torque_Nm.values()) > 10 * max(
        v.max for v in nominal.disturbance_torque_Nm.values())
    assert stuck.tilt_force_N["sp3"].max > 10 * nominal.tilt_force_N["sp3"].max
    during = (d.t_s >= 1.0) & (d.t_s < 3.0)
    assert stuck.faults[0].disturbance_torque_during_Nm == pytest.approx(np.abs(d.torque_Nm[during]).max())
