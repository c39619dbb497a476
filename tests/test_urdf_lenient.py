"""URDFs as they come (``smms.robots.urdf``): continuous joints, massless moving links, sensor
links whose own inertia is inconsistent, a branching tree reduced to the chain to a tip,
limits per the URDF spec and payloads in a tool frame.

Every reference value comes from Pinocchio 4.1 (an independent rigid-body library) reading the
same file: ``buildModelFromUrdf`` (continuous joints are its nq = 2 unbounded revolute joints,
q = (cos θ, sin θ)), ``buildReducedModel`` for the locked joints, its merged ``inertias``,
``jointPlacements``, limits, ``crba`` and ``rnea``. The files are written here (small, in
tmp_path). Tolerances: 1e-12 absolute on placements and parameters, 1e-10 relative on M and
inverse dynamics (the same arithmetic up to rounding).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from smms.robots.description import RobotError
from smms.robots.urdf import MasslessLinkWarning, load_urdf

pin = pytest.importorskip("pinocchio")

from chain_reference import to_pinocchio  # noqa: E402

ATOL = 1e-12


def _inertial(mass=1.0, ixx=0.01, iyy=0.01, izz=0.01, xyz="0 0 0.1"):
    return (f'<inertial><origin xyz="{xyz}" rpy="0.1 0.2 0.3"/><mass value="{mass}"/>'
            f'<inertia ixx="{ixx}" ixy="0.001" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/>'
            '</inertial>')


def _link(name, inertial=True, **kw):
    return f'  <link name="{name}">{_inertial(**kw) if inertial else ""}</link>\n'


def _joint(name, parent, child, jtype="revolute", xyz="0 0 0.2", rpy="0.2 -0.1 0.3",
           axis="0 0 1", limit='<limit lower="-2" upper="2" velocity="3" effort="10"/>'):
    return (f'  <joint name="{name}" type="{jtype}"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
            f'{limit}</joint>\n')


def _write(tmp_path, body, name="robot.urdf"):
    path = tmp_path / name
    path.write_text(f'<?xml version="1.0"?>\n<robot name="t">\n{body}</robot>\n')
    return path


def _pin_q(model, q):
    """Pinocchio's configuration for joint angles ``q`` (cos/sin on nq = 2 joints)."""
    out = []
    for i in range(1, model.njoints):
        if model.joints[i].nq == 2:
            out += [math.cos(q[i - 1]), math.sin(q[i - 1])]
        else:
            out.append(q[i - 1])
    return np.array(out)


def _same_model(desc, ref, rng, armature=False):
    """Placements, merged inertias, M and rnea of ``desc`` equal Pinocchio's ``ref``."""
    assert desc.n == ref.njoints - 1
    for i in range(desc.n):
        np.testing.assert_allclose(desc.rotation[i], ref.jointPlacements[i + 1].rotation,
                                   atol=ATOL)
        np.testing.assert_allclose(desc.translation[i],
                                   ref.jointPlacements[i + 1].translation, atol=ATOL)
        np.testing.assert_allclose(desc.inertia[i], ref.inertias[i + 1].toDynamicParameters(),
                                   atol=ATOL)
    mine = to_pinocchio(desc)
    dm, dr = mine.createData(), ref.createData()
    for _ in range(10):
        q = rng.uniform(-1.5, 1.5, desc.n)
        v, a = rng.normal(size=desc.n), rng.normal(size=desc.n)
        qr = _pin_q(ref, q)
        m1, m2 = pin.crba(mine, dm, q), pin.crba(ref, dr, qr)
        m1, m2 = np.triu(m1) + np.triu(m1, 1).T, np.triu(m2) + np.triu(m2, 1).T
        scale = max(1.0, float(np.abs(m2).max()))
        assert np.abs(m1 - m2).max() <= 1e-10 * scale
        t1, t2 = pin.rnea(mine, dm, q, v, a), pin.rnea(ref, dr, qr, v, a)
        assert np.abs(t1 - t2).max() <= 1e-10 * max(1.0, float(np.abs(t2).max()))


def test_continuous_joints_load_like_pinocchio(tmp_path):
    """Continuous joints (Jaco2/Gen3, PR2 wrists) are unbounded revolute joints; their
    <limit> gives effort and velocity only."""
    body = ('  <link name="base"/>\n' + _link("l1") + _link("l2") + _link("l3", mass=0.5)
            + _joint("j1", "base", "l1", "continuous", limit="")
            + _joint("j2", "l1", "l2", axis="0 1 0")
            + _joint("j3", "l2", "l3", "continuous", axis="1 0 0",
                     limit='<limit effort="7" velocity="1.5"/>'))
    path = _write(tmp_path, body)
    desc = load_urdf(path)
    ref = pin.buildModelFromUrdf(str(path))
    assert [ref.joints[i].nq for i in range(1, 4)] == [2, 1, 2]
    _same_model(desc, ref, np.random.default_rng(1))
    assert desc.lower.tolist() == [-math.inf, -2.0, -math.inf]
    assert desc.upper.tolist() == [math.inf, 2.0, math.inf]
    # Pinocchio's effort/velocity limits (per velocity index) are the same
    np.testing.assert_array_equal(desc.effort, ref.effortLimit)
    np.testing.assert_array_equal(desc.velocity, ref.velocityLimit)


def test_limit_without_lower_upper_is_zero_per_the_spec(tmp_path):
    """URDF spec: lower and upper default to 0 (Pinocchio reads the same)."""
    body = ('  <link name="base"/>\n' + _link("l1") + _link("l2")
            + _joint("j1", "base", "l1")
            + _joint("j2", "l1", "l2", limit='<limit effort="3" velocity="2"/>'))
    path = _write(tmp_path, body)
    desc = load_urdf(path)
    ref = pin.buildModelFromUrdf(str(path))
    np.testing.assert_array_equal(desc.lower, ref.lowerPositionLimit)
    np.testing.assert_array_equal(desc.upper, ref.upperPositionLimit)
    assert desc.lower[1] == 0.0 and desc.upper[1] == 0.0


def test_massless_moving_link_warns_and_matches_pinocchio(tmp_path):
    """A moving link without <inertial> is massless in Pinocchio; here too, with a warning."""
    body = ('  <link name="base"/>\n' + _link("l1") + _link("l2", inertial=False)
            + _link("l3") + _joint("j1", "base", "l1") + _joint("j2", "l1", "l2")
            + _joint("j3", "l2", "l3", axis="0 1 0"))
    path = _write(tmp_path, body)
    with pytest.warns(MasslessLinkWarning, match=r"link 'l2': no <inertial> on a moving"):
        desc = load_urdf(path)
    assert np.all(desc.inertia[1] == 0.0)
    _same_model(desc, pin.buildModelFromUrdf(str(path)), np.random.default_rng(2))


def test_sensor_link_checked_on_the_merged_body(tmp_path):
    """A camera fixed to a moving link whose own inertia breaks the triangle inequality (as
    in ANYmal-C, PR2, TIAGo) loads: the merged body is consistent, and equals Pinocchio's."""
    bad = dict(mass=0.05, ixx=0.002, iyy=1e-5, izz=1e-5, xyz="0 0 0")
    body = ('  <link name="base"/>\n' + _link("l1") + _link("l2") + _link("cam", **bad)
            + _joint("j1", "base", "l1") + _joint("j2", "l1", "l2", axis="0 1 0")
            + _joint("cam_joint", "l2", "cam", "fixed", xyz="0.05 0 0.1", limit=""))
    path = _write(tmp_path, body)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        desc = load_urdf(path)
    _same_model(desc, pin.buildModelFromUrdf(str(path)), np.random.default_rng(3))
    # the camera alone in a moving body: refused, naming the body
    body2 = ('  <link name="base"/>\n' + _link("l1") + _link("l2", inertial=False)
             + _link("cam", **bad) + _joint("j1", "base", "l1") + _joint("j2", "l1", "l2")
             + _joint("cam_joint", "l2", "cam", "fixed", limit=""))
    with pytest.warns(MasslessLinkWarning), pytest.raises(
            RobotError, match=r"link 'l2': .*(triangle|positive).*the merged body"):
        load_urdf(_write(tmp_path, body2, "bad.urdf"))


def _tree(tmp_path):
    """base - j1 - l1 - j2 (continuous) - l2 - j3 - l3 - tool (fixed), with a two-joint
    finger branch on l1 (f1, f2) and a camera on l2."""
    body = ('  <link name="base"/>\n' + _link("l1") + _link("l2") + _link("l3")
            + _link("tool", mass=0.2) + _link("fa") + _link("fb", mass=0.3)
            + _link("cam", mass=0.05, ixx=0.002, iyy=1e-5, izz=1e-5)
            + _joint("j1", "base", "l1")
            + _joint("j2", "l1", "l2", "continuous", axis="0 1 0", limit="")
            + _joint("j3", "l2", "l3", axis="1 0 0")
            + _joint("tool_joint", "l3", "tool", "fixed", xyz="0 0 0.1", limit="")
            + _joint("f1", "l1", "fa", xyz="0.1 0 0", axis="0 1 0")
            + _joint("f2", "fa", "fb", "prismatic", xyz="0.05 0 0", axis="1 0 0",
                     limit='<limit lower="0" upper="0.04" velocity="0.1" effort="20"/>')
            + _joint("cam_joint", "l2", "cam", "fixed", xyz="0 0.05 0", limit=""))
    return _write(tmp_path, body, "tree.urdf")


@pytest.mark.parametrize("lock", [None, {"f1": 0.7, "f2": 0.03}])
def test_tip_reduces_a_tree_like_build_reduced_model(tmp_path, lock):
    """plant.tip: the chain to the tip, the finger branch locked at plant.lock or 0 and
    merged — Pinocchio's buildReducedModel at that configuration."""
    path = _tree(tmp_path)
    with pytest.raises(RobotError, match=r"link 'l1': the chain branches .*plant\.tip"):
        load_urdf(path)
    desc = load_urdf(path, lock=lock, tip="tool")
    assert desc.joint_names == ("j1", "j2", "j3")
    full = pin.buildModelFromUrdf(str(path))
    q = pin.neutral(full)
    for jn, value in (lock or {}).items():
        q[full.joints[full.getJointId(jn)].idx_q] = value
    ref = pin.buildReducedModel(full, [full.getJointId("f1"), full.getJointId("f2")], q)
    _same_model(desc, ref, np.random.default_rng(4))
    body, _, pos = desc.frame("tool")
    assert body == 2 and np.allclose(pos, [0, 0, 0.1])


def test_tip_errors(tmp_path):
    path = _tree(tmp_path)
    with pytest.raises(RobotError, match=r"link 'nowhere': named as the tip"):
        load_urdf(path, tip="nowhere")
    with pytest.raises(RobotError, match=r"joint 'f2': lock value 5.0 outside"):
        load_urdf(path, tip="tool", lock={"f2": 5.0})


def test_payload_in_a_tool_frame_matches_pinocchio(tmp_path):
    """payload_frame: a point mass at com in the tool link's frame is Pinocchio's body
    appended at that frame's placement."""
    path = _tree(tmp_path)
    desc = load_urdf(path, tip="tool")
    loaded = desc.with_payload(1.5, np.array([0.01, 0.02, 0.03]), frame="tool")
    ref = pin.buildReducedModel(pin.buildModelFromUrdf(str(path)),
                                [pin.buildModelFromUrdf(str(path)).getJointId(j)
                                 for j in ("f1", "f2")], pin.neutral(
                                     pin.buildModelFromUrdf(str(path))))
    fid = ref.getFrameId("tool")
    placement = ref.frames[fid].placement
    ref.appendBodyToJoint(3, pin.Inertia(1.5, np.array([0.01, 0.02, 0.03]), np.zeros((3, 3))),
                          placement)
    _same_model(loaded, ref, np.random.default_rng(5))
    with pytest.raises(RobotError, match=r"link 'base' is not part of a moving body"):
        desc.with_payload(1.0, np.zeros(3), frame="base")


def test_scenario_tip_and_payload_frame():
    """plant.tip on the shipped Panda (fingers off the chain to panda_hand, locked at 0) is
    the preset's arm; payload_frame = 'panda_hand' puts payload_com in the hand's frame."""
    from smms.scenario import ScenarioError, load_scenario

    base = load_scenario("panda-etc", {"duration": 0.01})
    hand = {"plant.tip": "panda_hand"}
    sc = load_scenario("panda-etc", {"duration": 0.01, **hand})
    np.testing.assert_array_equal(sc.theta, base.theta)
    com = [0.01, 0.0, 0.05]
    sc = load_scenario("panda-etc", {"duration": 0.01, "plant.slaves.2.payload_com": com,
                                     "plant.slaves.2.payload_frame": "panda_hand"})
    desc = sc.model.desc
    body, rot, pos = desc.frame("panda_hand")
    assert body == 6
    want = desc.with_payload(1.0, rot @ np.array(com) + pos).inertia.reshape(-1)
    np.testing.assert_allclose(sc.theta[3, :70], want, atol=1e-15)
    with pytest.raises(ScenarioError) as err:
        load_scenario("panda-etc", {"plant.slaves.2.payload_frame": "panda_link0"})
    assert err.value.key == "plant.slaves[2].payload_frame"
    with pytest.raises(ScenarioError) as err:
        load_scenario("panda-etc", {"plant.tip": "nowhere"})
    assert err.value.key == "plant.tip"
