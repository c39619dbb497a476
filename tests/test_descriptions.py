"""Robot descriptions (``smms.robots.description``, ``urdf``, ``dh``, ``library``).

Reference values come from Pinocchio 4.1 (an independent rigid-body library): its own URDF
parser (``buildModelFromUrdf``, the Panda's fingers locked with ``buildReducedModel``) for
placements, per-link dynamic parameters, forward kinematics, ``crba`` and ``rnea``; SciPy's
``Rotation`` for URDF roll-pitch-yaw; the textbook mass matrix of the two-link planar arm
(Spong, Hutchinson & Vidyasagar, *Robot Modeling and Control*, 2nd ed., Sec. 6.4) for DH.
The UR5 of the reference cases is ``shared/reference/robots/ur5_robot.urdf``
(``shared/reference/README.md``).

Tolerances: placements and parameters 1e-12 absolute (the same arithmetic up to rounding);
forward kinematics 1e-12; M(q) and inverse dynamics 1e-10 relative to the largest entry.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from smms.robots.description import (
    PRISMATIC,
    REVOLUTE,
    ChainDescription,
    RobotError,
    dynamic_parameters,
    rpy_matrix,
)
from smms.robots.dh import from_dh
from smms.robots.library import data_path, documented_armature, shipped, shipped_names
from smms.robots.urdf import load_urdf

pin = pytest.importorskip("pinocchio")

from chain_reference import joint_axis, to_pinocchio, to_urdf, urdf_model  # noqa: E402

ATOL = 1e-12
RTOL_DYN = 1e-10
N_RANDOM = 200
LOCKS = {"panda": {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}}


def _reference_ur5() -> Path | None:
    here = Path(__file__).resolve()
    for cand in (here.parent / "reference" / "robots" / "ur5_robot.urdf",
                 here.parents[2] / "shared" / "reference" / "robots" / "ur5_robot.urdf",
                 Path("/work/shared/reference/robots/ur5_robot.urdf")):
        if cand.is_file():
            return cand
    return None


def _rel_close(a: np.ndarray, b: np.ndarray, rtol: float = RTOL_DYN) -> bool:
    scale = max(1.0, float(np.max(np.abs(b))))
    return float(np.max(np.abs(a - b))) <= rtol * scale


def _random_q(desc: ChainDescription, rng: np.random.Generator) -> np.ndarray:
    lo = np.where(np.isfinite(desc.lower), desc.lower, -math.pi)
    hi = np.where(np.isfinite(desc.upper), desc.upper, math.pi)
    return rng.uniform(lo, hi)


def _pin_urdf(name: str):
    return urdf_model(data_path(name), LOCKS.get(name))


# =========================================================================== shipped robots
def test_shipped_names_and_dof():
    names = shipped_names()
    assert {"panda", "ur5"} <= set(names) and len(names) >= 3
    dof = {name: shipped(name).n for name in names}
    assert dof["panda"] == 7 and dof["ur5"] == 6
    assert all(d in (6, 7) for d in dof.values())
    assert shipped("panda").source == "panda"
    assert shipped("panda").joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))


def test_unknown_shipped_name():
    with pytest.raises(RobotError, match="unknown robot 'kuka'.*panda"):
        shipped("kuka")


def test_shipped_with_extra_lock():
    """Extra locks on top of the Panda's finger locks: joint 7 locked at 0.3 rad."""
    six = shipped("panda", lock={"panda_joint7": 0.3})
    assert six.n == 6 and six.joint_names[-1] == "panda_joint6"
    ref = urdf_model(data_path("panda"), {**LOCKS["panda"], "panda_joint7": 0.3})
    for i in range(6):
        np.testing.assert_allclose(six.inertia[i], ref.inertias[i + 1].toDynamicParameters(),
                                   rtol=0, atol=ATOL)
    assert shipped("panda").n == 7  # the cached description is untouched
    with pytest.raises(RobotError, match="joint 'nope': named in lock"):
        shipped("ur5", lock={"nope": 0.0})


@pytest.mark.parametrize("name", shipped_names())
def test_shipped_matches_pinocchio_urdf(name):
    """Placements, axes, per-link parameters and limits equal Pinocchio's URDF model."""
    desc = shipped(name)
    model = _pin_urdf(name)
    data = model.createData()
    assert model.nq == model.nv == desc.n
    assert [model.names[i + 1] for i in range(desc.n)] == list(desc.joint_names)
    for i in range(desc.n):
        placement = model.jointPlacements[i + 1]
        np.testing.assert_allclose(desc.rotation[i], placement.rotation, rtol=0, atol=ATOL)
        np.testing.assert_allclose(desc.translation[i], placement.translation, rtol=0, atol=ATOL)
        np.testing.assert_allclose(desc.inertia[i], model.inertias[i + 1].toDynamicParameters(),
                                   rtol=0, atol=ATOL)
        np.testing.assert_allclose(desc.axis[i], joint_axis(model, data, i + 1), atol=ATOL)
    np.testing.assert_array_equal(desc.lower, model.lowerPositionLimit)
    np.testing.assert_array_equal(desc.upper, model.upperPositionLimit)
    np.testing.assert_array_equal(desc.velocity, model.velocityLimit)
    np.testing.assert_array_equal(desc.effort, model.effortLimit)
    np.testing.assert_array_equal(desc.armature, np.zeros(desc.n))
    np.testing.assert_array_equal(desc.gravity_dir, [0.0, 0.0, -1.0])


@pytest.mark.parametrize("name", shipped_names())
def test_shipped_forward_kinematics(name):
    """Every joint frame's pose equals Pinocchio's oMi on 200 random configurations."""
    desc = shipped(name)
    model = _pin_urdf(name)
    data = model.createData()
    rng = np.random.default_rng(1)
    for _ in range(N_RANDOM):
        q = _random_q(desc, rng)
        poses = desc.forward_kinematics(q)
        pin.forwardKinematics(model, data, q)
        for i in range(desc.n):
            np.testing.assert_allclose(poses[i], data.oMi[i + 1].homogeneous, rtol=0, atol=ATOL)


@pytest.mark.parametrize("name", shipped_names())
def test_to_pinocchio_dynamics_equal_urdf_model(name):
    """to_pinocchio(desc) gives the same crba and rnea as Pinocchio's URDF model."""
    desc = shipped(name)
    ref = _pin_urdf(name)
    mine = to_pinocchio(desc)
    d_ref, d_mine = ref.createData(), mine.createData()
    np.testing.assert_allclose(mine.gravity.linear, ref.gravity.linear, rtol=0, atol=1e-15)
    rng = np.random.default_rng(2)
    for _ in range(N_RANDOM):
        q = _random_q(desc, rng)
        v, a = rng.normal(size=desc.n), rng.normal(size=desc.n)
        m_ref = pin.crba(ref, d_ref, q)
        m_mine = pin.crba(mine, d_mine, q)
        m_ref = np.triu(m_ref) + np.triu(m_ref, 1).T
        m_mine = np.triu(m_mine) + np.triu(m_mine, 1).T
        assert _rel_close(m_mine, m_ref)
        assert _rel_close(pin.rnea(mine, d_mine, q, v, a), pin.rnea(ref, d_ref, q, v, a))


def test_shipped_ur5_is_the_reference_ur5():
    """The shipped ur5 is dynamically identical to the reference cases' UR5 file."""
    path = _reference_ur5()
    if path is None:
        pytest.skip("shared/reference/robots/ur5_robot.urdf not found beside the repository")
    ref = load_urdf(path)
    mine = shipped("ur5")
    assert ref.joint_names == mine.joint_names
    for key, value in mine.as_arrays().items():
        np.testing.assert_array_equal(value, ref.as_arrays()[key], err_msg=key)
    # and through Pinocchio's parser on the reference file itself
    pref = urdf_model(path)
    pmine = to_pinocchio(mine)
    dref, dmine = pref.createData(), pmine.createData()
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, v, a = rng.uniform(-3, 3, 6), rng.normal(size=6), rng.normal(size=6)
        assert _rel_close(pin.rnea(pmine, dmine, q, v, a), pin.rnea(pref, dref, q, v, a))


def test_panda_without_lock_is_refused():
    with pytest.raises(RobotError, match=r"panda\.urdf: joint 'panda_finger_joint2': <mimic>"):
        load_urdf(data_path("panda"))
    # with only the mimic finger locked, the other finger is the chain's 8th joint
    eight = load_urdf(data_path("panda"), lock={"panda_finger_joint2": 0.0})
    assert eight.n == 8 and eight.joint_names[-1] == "panda_finger_joint1"
    assert eight.joint_type[-1] == PRISMATIC


def test_documented_armature():
    for name in shipped_names():
        doc = documented_armature(name)
        if doc is None:
            continue
        values, source = doc
        assert values.shape == (shipped(name).n,) and np.all(values > 0) and source
    panda, _ = documented_armature("panda")
    # Franka motor inertia x gear ratio^2 (franka_description robots/fp3/dynamics.yaml)
    np.testing.assert_allclose(panda, [4.206399e-5 * 120**2] * 2 + [3.211626e-5 * 120**2] * 2
                               + [3.211626e-5 * 80**2] * 3, rtol=1e-9)
    assert documented_armature("xarm7") is None


def test_data_readme_lists_every_file():
    data = Path(data_path("ur5")).parent
    readme = (data / "README.md").read_text()
    for name in shipped_names():
        file = Path(data_path(name)).name
        assert file in readme
        head = Path(data_path(name)).read_text()[:1200]
        assert "example-robot-data" in head and "Licence" in head


# =========================================================================== description API
def test_arrays_are_read_only_and_typed():
    desc = shipped("ur5")
    assert desc.joint_type.dtype == np.int64 and desc.inertia.dtype == np.float64
    with pytest.raises(ValueError):
        desc.inertia[0, 0] = 1.0
    with pytest.raises(AttributeError):
        desc.name = "x"  # type: ignore[misc]
    assert set(desc.as_arrays()) == {"joint_type", "axis", "rotation", "translation", "inertia",
                                     "armature", "lower", "upper", "velocity", "effort",
                                     "gravity_dir"}


def test_shape_errors():
    desc = shipped("ur5")
    with pytest.raises(RobotError, match="inertia has shape"):
        desc.replace(inertia=np.zeros((5, 10)))
    with pytest.raises(RobotError, match="q needs 6 values"):
        desc.forward_kinematics(np.zeros(7))


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_with_payload_equals_point_mass_body(name):
    """with_payload = appending a point-mass body to the last joint in Pinocchio."""
    desc = shipped(name)
    mass, com = 0.75, np.array([0.02, -0.01, 0.05])
    loaded = desc.with_payload(mass, com)
    ref = _pin_urdf(name)
    ref.appendBodyToJoint(desc.n, pin.Inertia(mass, com, np.zeros((3, 3))), pin.SE3.Identity())
    np.testing.assert_allclose(loaded.inertia[-1], ref.inertias[desc.n].toDynamicParameters(),
                               rtol=0, atol=ATOL)
    mine = to_pinocchio(loaded)
    d_ref, d_mine = ref.createData(), mine.createData()
    rng = np.random.default_rng(4)
    for _ in range(50):
        q = _random_q(desc, rng)
        v, a = rng.normal(size=desc.n), rng.normal(size=desc.n)
        assert _rel_close(pin.rnea(mine, d_mine, q, v, a), pin.rnea(ref, d_ref, q, v, a))
    np.testing.assert_array_equal(desc.with_payload(0.0, com).inertia, desc.inertia)
    with pytest.raises(RobotError, match="payload mass"):
        desc.with_payload(-1.0, com)
    with pytest.raises(RobotError, match="payload com"):
        desc.with_payload(1.0, [0.0, 0.0])


def test_with_armature_adds_diagonal():
    desc = shipped("panda")
    arm, _ = documented_armature("panda")
    with_arm = desc.with_armature(arm)
    np.testing.assert_array_equal(with_arm.armature, arm)
    np.testing.assert_array_equal(desc.with_armature(0.1).armature, np.full(7, 0.1))
    m0, m1 = to_pinocchio(desc), to_pinocchio(with_arm)
    q = np.array([0.1, -0.5, 0.3, -2.0, 0.2, 1.5, 0.4])
    a0 = pin.crba(m0, m0.createData(), q)
    a1 = pin.crba(m1, m1.createData(), q)
    np.testing.assert_allclose(np.diag(a1) - np.diag(a0), arm, rtol=1e-12)
    with pytest.raises(RobotError, match="7 values"):
        desc.with_armature(np.ones(6))
    with pytest.raises(RobotError, match=">= 0"):
        desc.with_armature(-0.1)


def test_validate_names_the_link():
    desc = shipped("ur5")
    bad = np.array(desc.inertia)
    bad[2, 0] = -1.0
    with pytest.raises(RobotError, match="link 'forearm_link': negative mass"):
        desc.replace(inertia=bad).validate()
    bad = np.array(desc.inertia)
    bad[1] = dynamic_parameters(1.0, np.zeros(3), np.diag([1.0, 1.0, 3.0]))
    with pytest.raises(RobotError, match="link 'upper_arm_link': .*triangle"):
        desc.replace(inertia=bad).validate()
    bad[1] = dynamic_parameters(1.0, np.zeros(3), np.diag([1.0, 1.0, -0.1]))
    with pytest.raises(RobotError, match="link 'upper_arm_link': .*not positive"):
        desc.replace(inertia=bad).validate()
    # a zero-mass link with zero inertia is allowed (module docstring)
    ok = np.array(desc.inertia)
    ok[5] = 0.0
    desc.replace(inertia=ok).validate()
    axis = np.array(desc.axis)
    axis[0] = [0.0, 0.0, 2.0]
    with pytest.raises(RobotError, match="joint 'shoulder_pan_joint': axis"):
        desc.replace(axis=axis).validate()


# =========================================================================== URDF: rpy, errors
@given(st.lists(st.floats(-math.pi, math.pi), min_size=3, max_size=3))
@settings(max_examples=100, deadline=None)
def test_rpy_matches_scipy(rpy):
    """URDF rpy = extrinsic x-y-z (R = Rz(y) Ry(p) Rx(r)), as SciPy's 'xyz' Euler angles."""
    np.testing.assert_allclose(rpy_matrix(np.array(rpy)),
                               Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-14)


LINK = """  <link name="{name}">
    <inertial><origin xyz="0 0 0.1"/><mass value="{mass}"/>
      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
"""


def _joint(name, parent, child, jtype="revolute", extra=""):
    return (f'  <joint name="{name}" type="{jtype}"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="0 0 0.2" rpy="0 0 0"/><axis xyz="0 0 1"/>'
            f'<limit lower="-1" upper="1" velocity="1" effort="1"/>{extra}</joint>\n')


def _write(tmp_path, body: str, name="robot.urdf") -> Path:
    path = tmp_path / name
    path.write_text(f'<?xml version="1.0"?>\n<robot name="t">\n{body}</robot>\n')
    return path


def _link(name, mass=1.0, ixx=0.01):
    return LINK.format(name=name, mass=mass, ixx=ixx)


def test_small_urdf_loads(tmp_path):
    body = ('  <link name="base"/>\n' + _link("l1") + _link("l2")
            + _joint("j1", "base", "l1") + _joint("j2", "l1", "l2", "prismatic"))
    desc = load_urdf(_write(tmp_path, body))
    assert desc.joint_names == ("j1", "j2") and desc.link_names == ("l1", "l2")
    np.testing.assert_array_equal(desc.joint_type, [REVOLUTE, PRISMATIC])
    assert desc.name == "t" and desc.source.endswith("robot.urdf")


@pytest.mark.parametrize("case, pattern", [
    ("floating", r"robot\.urdf: joint 'j2': floating"),
    ("planar", r"robot\.urdf: joint 'j2': planar"),
    ("unknown", r"robot\.urdf: joint 'j2': unknown joint type 'spherical'"),
    ("mimic", r"robot\.urdf: joint 'j2': <mimic>"),
    ("branch", r"robot\.urdf: link 'l1': the chain branches .*'j2', 'j3'"),
    ("not_pd", r"robot\.urdf: link 'l2': inertia about the centre of mass is not positive"),
    ("triangle", r"robot\.urdf: link 'l2': .*triangle inequality"),
    ("negative_mass", r"robot\.urdf: link 'l2': negative mass"),
    ("no_moving", r"robot\.urdf: no revolute, continuous or prismatic joint"),
    ("bad_number", r"robot\.urdf: joint 'j2': origin xyz '0 0 x' is not 3 finite numbers"),
    ("undefined_link", r"robot\.urdf: joint 'j2': child link 'nowhere' is not defined"),
    ("two_parents", r"robot\.urdf: link 'l2': child of two joints"),
    ("lock_unknown", r"robot\.urdf: joint 'zz': named in lock but not in the file"),
    ("lock_outside", r"robot\.urdf: joint 'j2': lock value 5.0 outside its limits"),
    ("zero_axis", r"robot\.urdf: joint 'j2': axis is the zero vector"),
])
def test_bad_urdf_errors(tmp_path, case, pattern):
    base = '  <link name="base"/>\n' + _link("l1") + _joint("j1", "base", "l1")
    lock = None
    if case in ("floating", "planar"):
        body = base + _link("l2") + _joint("j2", "l1", "l2", case)
    elif case == "unknown":
        body = base + _link("l2") + _joint("j2", "l1", "l2", "spherical")
    elif case == "mimic":
        body = base + _link("l2") + _joint("j2", "l1", "l2", extra='<mimic joint="j1"/>')
    elif case == "branch":
        body = (base + _link("l2") + _link("l3") + _joint("j2", "l1", "l2")
                + _joint("j3", "l1", "l3"))
    elif case == "not_pd":
        body = base + _link("l2", ixx=-0.01) + _joint("j2", "l1", "l2")
    elif case == "triangle":
        body = base + _link("l2", ixx=0.05) + _joint("j2", "l1", "l2")
    elif case == "negative_mass":
        body = base + _link("l2", mass=-1.0) + _joint("j2", "l1", "l2")
    elif case == "no_moving":
        body = '  <link name="base"/>\n' + _link("l1") + _joint("j1", "base", "l1", "fixed")
    elif case == "bad_number":
        body = base + _link("l2") + _joint("j2", "l1", "l2").replace(
            'xyz="0 0 0.2"', 'xyz="0 0 x"')
    elif case == "undefined_link":
        body = base + _joint("j2", "l1", "nowhere")
    elif case == "two_parents":
        body = (base + _link("l2") + _joint("j2", "l1", "l2") + _joint("j3", "base", "l2"))
    elif case == "lock_unknown":
        body, lock = base, {"zz": 0.0}
    elif case == "lock_outside":
        body, lock = base + _link("l2") + _joint("j2", "l1", "l2"), {"j2": 5.0}
    elif case == "zero_axis":
        body = base + _link("l2") + _joint("j2", "l1", "l2").replace(
            'axis xyz="0 0 1"', 'axis xyz="0 0 0"')
    else:  # pragma: no cover
        raise AssertionError(case)
    path = _write(tmp_path, body)
    with pytest.raises(RobotError, match=pattern) as info:
        load_urdf(path, lock=lock)
    assert str(info.value).startswith(str(path))


def test_malformed_xml_names_file_and_line(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text('<?xml version="1.0"?>\n<robot name="t">\n  <link name="a">\n'
                    '  </lnk>\n</robot>\n')
    with pytest.raises(RobotError, match=r"broken\.urdf:4: malformed XML"):
        load_urdf(path)


def test_missing_file(tmp_path):
    with pytest.raises(RobotError, match=r"nothing\.urdf: no such file"):
        load_urdf(tmp_path / "nothing.urdf")


def test_locked_and_fixed_joints_merge_like_pinocchio(tmp_path):
    """A locked revolute joint and a fixed tool link merge into the parent like
    buildReducedModel; a continuous joint may be locked."""
    body = ('  <link name="base"/>\n' + _link("l1") + _link("l2") + _link("l3") + _link("tool")
            + _joint("j1", "base", "l1")
            + _joint("j2", "l1", "l2").replace('rpy="0 0 0"', 'rpy="0.3 -0.2 0.1"')
            + _joint("j3", "l2", "l3", "continuous").replace("<limit", "<nolimit")
            + _joint("tool_joint", "l3", "tool", "fixed").replace('xyz="0 0 0.2"',
                                                                  'xyz="0.05 0.02 0.1"'))
    path = _write(tmp_path, body)
    desc = load_urdf(path, lock={"j3": 0.4})
    assert desc.joint_names == ("j1", "j2")
    ref = pin.buildModelFromUrdf(str(path))
    q = pin.neutral(ref)
    jid = ref.getJointId("j3")
    q[ref.joints[jid].idx_q: ref.joints[jid].idx_q + 2] = [math.cos(0.4), math.sin(0.4)]
    ref = pin.buildReducedModel(ref, [jid], q)
    for i in range(2):
        np.testing.assert_allclose(desc.inertia[i], ref.inertias[i + 1].toDynamicParameters(),
                                   rtol=0, atol=ATOL)
        np.testing.assert_allclose(desc.rotation[i], ref.jointPlacements[i + 1].rotation,
                                   atol=ATOL)


# =========================================================================== URDF round trips
def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


finite = st.floats(-1.0, 1.0, allow_nan=False, width=64)
angle = st.floats(-math.pi, math.pi, allow_nan=False)
vec3 = st.lists(finite, min_size=3, max_size=3)
rpy3 = st.lists(angle, min_size=3, max_size=3)
axis3 = vec3.filter(lambda v: np.linalg.norm(v) > 0.1)
link_st = st.fixed_dictionaries({
    "type": st.sampled_from([REVOLUTE, PRISMATIC]),
    "axis": st.one_of(axis3, st.sampled_from([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, -1, 0]])),
    "rpy": rpy3, "xyz": vec3,
    "mass": st.floats(0.05, 10.0), "com": vec3, "inertia_rpy": rpy3,
    # a density's principal moments: I = tr(S) 1 - S for S = diag(s) >= 0 (triangle holds)
    "s": st.lists(st.floats(1e-4, 0.5), min_size=3, max_size=3),
    "split": st.one_of(st.none(), st.tuples(st.floats(0.1, 0.9), rpy3, vec3)),
    "mid": st.one_of(st.none(), st.tuples(rpy3, vec3)),
})


def _chain(links, with_mid: bool) -> tuple[ChainDescription, dict]:
    """A random chain and the to_urdf arguments that write it.

    Each link's ``rpy``/``xyz`` is its joint's URDF ``<origin>``; with ``with_mid`` and a
    link's ``mid`` = (rpy, xyz) a fixed frame comes first, so the expected placement is the
    product of the two (composed here with SciPy, independently of the loader), and part of
    the link's inertia hangs on a fixed child (``split``)."""
    n = len(links)
    rot, trans, inertia = [], [], []
    for lk in links:
        r, p = Rotation.from_euler("xyz", lk["rpy"]).as_matrix(), np.array(lk["xyz"], float)
        if with_mid and lk["mid"] is not None:
            r1 = Rotation.from_euler("xyz", lk["mid"][0]).as_matrix()
            r, p = r1 @ r, r1 @ p + np.array(lk["mid"][1], float)
        rot.append(r)
        trans.append(p)
        s = np.array(lk["s"])
        principal = np.diag(s.sum() - s)
        ri = Rotation.from_euler("xyz", lk["inertia_rpy"]).as_matrix()
        inertia.append(dynamic_parameters(lk["mass"], np.array(lk["com"]), ri @ principal @ ri.T))
    desc = ChainDescription(
        name="random", source="hypothesis",
        joint_names=tuple(f"j{i}" for i in range(n)), link_names=tuple(f"l{i}" for i in range(n)),
        joint_type=np.array([lk["type"] for lk in links]),
        axis=np.array([_unit(lk["axis"]) for lk in links]),
        rotation=np.array(rot), translation=np.array(trans),
        inertia=np.array(inertia), armature=np.zeros(n),
        lower=np.full(n, -2.0), upper=np.full(n, 2.0), velocity=np.full(n, 3.0),
        effort=np.full(n, 50.0),
    ).validate()
    kwargs = dict(inertia_rpy=[np.array(lk["inertia_rpy"]) for lk in links],
                  origin_rpy=[lk["rpy"] for lk in links])
    if with_mid:
        kwargs.update(split_placement=[lk["mid"] for lk in links],
                      split_inertia=[lk["split"] for lk in links])
    return desc, kwargs


def _assert_same(a: ChainDescription, b: ChainDescription, atol=1e-12):
    assert a.joint_names == b.joint_names and a.link_names == b.link_names
    for key, value in a.as_arrays().items():
        np.testing.assert_allclose(value, b.as_arrays()[key], rtol=0, atol=atol, err_msg=key)


@given(st.lists(link_st, min_size=1, max_size=6))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
def test_urdf_round_trip(tmp_path, links):
    """Random valid chains -> URDF text -> load_urdf give the same arrays, also when each
    placement passes through a fixed frame and part of each link hangs on a fixed child."""
    desc, kwargs = _chain(links, with_mid=False)
    path = to_urdf(desc, tmp_path / "plain.urdf", **kwargs)
    _assert_same(load_urdf(path).replace(name="random", source="hypothesis"), desc)
    desc, kwargs = _chain(links, with_mid=True)
    path = to_urdf(desc, tmp_path / "split.urdf", **kwargs)
    loaded = load_urdf(path)
    _assert_same(loaded.replace(name="random", source="hypothesis"), desc, atol=1e-11)
    # and Pinocchio's parser of the same split file agrees with ours
    model = pin.buildModelFromUrdf(str(path))
    for i in range(desc.n):
        np.testing.assert_allclose(loaded.inertia[i], model.inertias[i + 1].toDynamicParameters(),
                                   rtol=0, atol=1e-11)
        placement = model.jointPlacements[i + 1]
        np.testing.assert_allclose(loaded.translation[i], placement.translation, rtol=0,
                                   atol=1e-12)
        np.testing.assert_allclose(loaded.rotation[i], placement.rotation, rtol=0, atol=1e-12)


# =========================================================================== DH
def test_dh_two_link_planar_arm_mass_matrix():
    """Standard DH two-link planar arm: M(q) equals the textbook closed form (SHV Sec. 6.4)."""
    m1, m2, l1, l2, lc1, lc2, i1, i2 = 1.3, 0.8, 0.9, 0.7, 0.4, 0.3, 0.07, 0.03
    rows = [
        dict(a=l1, alpha=0.0, d=0.0, mass=m1, com=[lc1 - l1, 0.0, 0.0],
             inertia=[0.01, i1, i1, 0.0, 0.0, 0.0]),
        dict(a=l2, alpha=0.0, d=0.0, mass=m2, com=[lc2 - l2, 0.0, 0.0],
             inertia=[0.01, i2, i2, 0.0, 0.0, 0.0]),
    ]
    desc = from_dh(rows, "standard", name="planar")
    model = to_pinocchio(desc)
    data = model.createData()
    rng = np.random.default_rng(5)
    for _ in range(N_RANDOM):
        q = rng.uniform(-math.pi, math.pi, 2)
        c2 = math.cos(q[1])
        m11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + i1 + i2
        m12 = m2 * (lc2**2 + l1 * lc2 * c2) + i2
        m22 = m2 * lc2**2 + i2
        mm = pin.crba(model, data, q)
        mm = np.triu(mm) + np.triu(mm, 1).T
        np.testing.assert_allclose(mm, [[m11, m12], [m12, m22]], rtol=1e-12, atol=1e-14)
    # the end of link 2 (a2 along x of joint frame 2) is at the textbook position
    q = np.array([0.3, -0.7])
    tip = desc.forward_kinematics(q)[1] @ np.array([l2, 0, 0, 1.0])
    np.testing.assert_allclose(tip[:2], [l1 * math.cos(q[0]) + l2 * math.cos(q.sum()),
                                         l1 * math.sin(q[0]) + l2 * math.sin(q.sum())],
                               atol=1e-14)


def _random_standard_rows(rng: np.random.Generator, n: int) -> list[dict]:
    rows = []
    for i in range(n):
        s = rng.uniform(0.01, 0.2, 3)
        r = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
        ic = r @ np.diag(s.sum() - s) @ r.T
        rows.append(dict(
            a=rng.uniform(-0.5, 0.5), alpha=rng.uniform(-math.pi, math.pi),
            d=rng.uniform(-0.5, 0.5), theta=rng.uniform(-math.pi, math.pi),
            type="prismatic" if i == 2 else "revolute",
            mass=rng.uniform(0.5, 5.0), com=rng.uniform(-0.2, 0.2, 3).tolist(),
            inertia=[ic[0, 0], ic[1, 1], ic[2, 2], ic[0, 1], ic[0, 2], ic[1, 2]],
        ))
    return rows


def _standard_to_modified(rows: list[dict]) -> list[dict]:
    """The same arm in modified DH: row i takes (a, α) of standard row i−1; link i's frame
    {i}_mod = {i}_std · (Tx(a_i) Rx(α_i))⁻¹, so com_mod = Rx(α_i) com + (a_i, 0, 0) and
    I_mod = Rx(α_i) I Rx(α_i)ᵀ (Craig Sec. 3.4 vs SHV Sec. 3.2)."""
    out = []
    for i, row in enumerate(rows):
        alpha = row["alpha"]
        rx = Rotation.from_euler("x", alpha).as_matrix()
        ixx, iyy, izz, ixy, ixz, iyz = row["inertia"]
        ic = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        im = rx @ ic @ rx.T
        out.append(dict(
            a=rows[i - 1]["a"] if i else 0.0, alpha=rows[i - 1]["alpha"] if i else 0.0,
            d=row["d"], theta=row["theta"], type=row["type"], mass=row["mass"],
            com=(rx @ np.array(row["com"]) + [row["a"], 0.0, 0.0]).tolist(),
            inertia=[im[0, 0], im[1, 1], im[2, 2], im[0, 1], im[0, 2], im[1, 2]],
        ))
    return out


def test_dh_standard_and_modified_give_the_same_dynamics():
    rng = np.random.default_rng(6)
    std = _random_standard_rows(rng, 6)
    a = to_pinocchio(from_dh(std, "standard"))
    b = to_pinocchio(from_dh(_standard_to_modified(std), "modified"))
    da, db = a.createData(), b.createData()
    for _ in range(N_RANDOM):
        q, v, acc = rng.uniform(-2, 2, 6), rng.normal(size=6), rng.normal(size=6)
        ma, mb = pin.crba(a, da, q), pin.crba(b, db, q)
        assert _rel_close(np.triu(ma), np.triu(mb))
        assert _rel_close(pin.rnea(a, da, q, v, acc), pin.rnea(b, db, q, v, acc))


def test_dh_modified_frames_follow_craig():
    """Modified DH: joint frame i = Craig's frame {i}: ^{i-1}T_i = Rx(α) Tx(a) Rz(θ+q) Tz(d)."""
    rows = [dict(a=0.1, alpha=0.4, d=0.2, theta=0.3, mass=1.0, com=[0, 0, 0],
                 inertia=[0.01, 0.01, 0.01, 0, 0, 0])]
    desc = from_dh(rows, "modified")
    q = 0.7
    t = desc.forward_kinematics(np.array([q]))[0]
    rx = Rotation.from_euler("x", 0.4).as_matrix()
    rz = Rotation.from_euler("z", 0.3 + q).as_matrix()
    np.testing.assert_allclose(t[:3, :3], rx @ rz, atol=1e-15)
    np.testing.assert_allclose(t[:3, 3], [0.1, 0, 0] + rx @ rz @ [0, 0, 0.2], atol=1e-15)


def test_dh_errors():
    row = dict(a=0.1, alpha=0.0, d=0.0, mass=1.0, com=[0, 0, 0],
               inertia=[0.01, 0.01, 0.01, 0, 0, 0])
    with pytest.raises(RobotError, match="convention"):
        from_dh([row], "craig")
    with pytest.raises(RobotError, match="row 0: missing 'mass'"):
        from_dh([{k: v for k, v in row.items() if k != "mass"}])
    with pytest.raises(RobotError, match=r"row 0: unknown keys \['offset'\]"):
        from_dh([dict(row, offset=0.1)])
    with pytest.raises(RobotError, match="row 0 .*negative mass"):
        from_dh([dict(row, mass=-1.0)])
    with pytest.raises(RobotError, match="row 0: 'com' must be 3"):
        from_dh([dict(row, com=[0, 0])])
    with pytest.raises(RobotError, match="links must be a list"):
        from_dh(None)
    with pytest.raises(RobotError, match="no rows"):
        from_dh([])
    with pytest.raises(RobotError, match="type must be"):
        from_dh([dict(row, type="spherical")])
    desc = from_dh([dict(row, armature=0.2), dict(row, type="prismatic", name="slide")])
    np.testing.assert_array_equal(desc.armature, [0.2, 0.0])
    assert desc.joint_names == ("joint1", "slide") and desc.source == "dh"
