"""ROS 2 bags (``--record-format ros2``, smms.live.ros2_bag, issue 21): a lockstep live run
recorded as MCAP with ros2msg schemas and CDR, read back by two independent readers —
``rosbags`` (the directory as a rosbag2 bag) and ``mcap-ros2-support`` — with values equal to
the run's result, and epoch log times."""

from __future__ import annotations

import time
import uuid

import numpy as np
import pytest

from smms.live.ros2_bag import Cdr, schema_text


def test_cdr_against_rosbags_serializer():
    """The hand-written CDR of a JointState equals rosbags' own serialization."""
    rosbags = pytest.importorskip("rosbags.typesys")
    from rosbags.typesys import Stores, get_typestore

    from smms.live.ros2_bag import joint_state_cdr

    ts = get_typestore(Stores.ROS2_HUMBLE)
    JS = ts.types["sensor_msgs/msg/JointState"]
    H = ts.types["std_msgs/msg/Header"]
    T = ts.types["builtin_interfaces/msg/Time"]
    msg = JS(header=H(stamp=T(sec=1797900000, nanosec=250_000_000), frame_id=""),
             name=["a", "bc"], position=np.array([1.0, -2.5]), velocity=np.array([0.0, 3.0]),
             effort=np.array([7.25, 1e-9]))
    ref = bytes(ts.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
    assert joint_state_cdr(1797900000.25, ["a", "bc"], [1.0, -2.5], [0.0, 3.0],
                           [7.25, 1e-9]) == ref
    assert rosbags is not None and Cdr().bytes() == b"\x00\x01\x00\x00"
    assert "MSG: builtin_interfaces/Time" in schema_text("sensor_msgs/msg/JointState")


def test_lockstep_run_as_a_ros2_bag(tmp_path):
    pytest.importorskip("rosbags")
    pytest.importorskip("mcap_ros2")
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from smms.live.recording import read_counts
    from smms.live.ros2_bag import write_bag_metadata
    from smms.live.run import LiveRun

    epoch = time.time()
    nodes = tmp_path / "nodes"
    with LiveRun("paper-etc", ["duration=0.2"], lockstep=True, nodes_dir=nodes,
                 run=f"bag{uuid.uuid4().hex[:6]}", timeout=60.0,
                 node_args=["--record-format", "ros2", "--record-epoch", repr(epoch)]) as live:
        live.start()
        live.run_clock()
        live.wait()
        res = live.result()
    assert res.summary["status"] == "ok"
    write_bag_metadata(nodes)
    dt = res.scenario.dt
    rows = {int(round(t / dt)): j for j, t in enumerate(res.t)}
    agents = {"master": 0, "slave1": 1, "slave2": 2, "slave3": 3}
    # rosbags: the directory is one rosbag2 bag; the types come from the files' own schemas
    ts = get_typestore(Stores.EMPTY)
    got: dict[str, list] = {}
    with Reader(nodes) as bag:
        for c in bag.connections:
            ts.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        assert bag.message_count == sum(sum(read_counts(p).values())
                                        for p in nodes.glob("*.mcap"))
        assert bag.start_time >= int(epoch) * 10**9  # epoch log times, not 1970
        for c, t_ns, raw in bag.messages():
            got.setdefault(c.topic, []).append((t_ns, ts.deserialize_cdr(raw, c.msgtype)))
    for name, k in agents.items():
        js = got[f"/{name}/joint_states"]
        assert len(js) == len(res.t)
        for t_ns, m in js:
            step = round((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 - epoch) / dt)
            assert abs(t_ns * 1e-9 - epoch - step * dt) < 1e-6
            j = rows[step]
            assert list(m.name) == ["joint1", "joint2"]
            np.testing.assert_array_equal(m.position, res.q[j, k])
            np.testing.assert_array_equal(m.velocity, res.dq[j, k])
            np.testing.assert_array_equal(m.effort, res.tau[j, k])
        st = got[f"/{name}/state"]
        for _, m in st:
            j = rows[round(m.t / dt)]
            assert list(m.names) == ["q", "dq", "x", "dx", "theta_hat", "tau"]
            x = np.split(m.data, np.cumsum(m.sizes)[:-1])[2]
            np.testing.assert_array_equal(x, res.x[j, k])
    ev = got["/master/events"]
    n_ctrl = sum(1 for _, m in ev if m.kind == "control")
    assert n_ctrl == res.summary["control_updates"][0]
    assert len(got["/master/tx"]) == res.summary["transmissions"]["forward"]
    assert all(m.kind == "master" and m.x.shape == (2,) for _, m in got["/master/tx"])
    # mcap-ros2-support decodes the same files from their embedded schemas
    with open(nodes / "slave2.mcap", "rb") as fh:
        m2 = [m for *_, m in make_reader(fh, decoder_factories=[DecoderFactory()])
              .iter_decoded_messages(topics=["/slave2/joint_states"])]
    assert [list(m.position) for m in m2] == \
        [list(m.position) for _, m in got["/slave2/joint_states"]]
