r"""ROS 2 bags: a node's recording as MCAP with ``ros2msg`` schemas and CDR messages
(``--record-format ros2``), which ``ros2 bag info/play``, Foxglove and ``rosbags`` read.

The same channels as the JSON layout (:mod:`smms.live.recording`), plus a standard
``JointState`` channel for each agent:

=========================  ==================================  ==================================
topic                      type                                fields
=========================  ==================================  ==================================
``/<node>/joint_states``   ``sensor_msgs/msg/JointState``      q (position), q̇ (velocity), τ
                                                               (effort) at each logged step
``/<node>/state``          ``smms_msgs/msg/State``             ``header``, ``names`` (the state
                                                               arrays' names, e.g. q, dq, x, dx,
                                                               theta_hat, tau), ``sizes``,
                                                               ``data`` (their values, concatenated)
``/<node>/tx``, ``/rx``    ``smms_msgs/msg/Message``           as ``smms.Message``; ``latency``
                                                               NaN on tx
``/<node>/events``         ``smms_msgs/msg/Event``             as ``smms.Event``
``/<node>/drops``          ``smms_msgs/msg/Drop``              as ``smms.Drop``
=========================  ==================================  ==================================

The ``smms_msgs`` definitions (:data:`SMMS_MSGS`) travel in each schema (the ``ros2msg``
encoding: the type's ``.msg`` text, then each dependency after a line of ``=`` and
``MSG: pkg/Type``), so a reader needs no ROS package. Every record keeps its run time ``t``
(s) as a field; its MCAP ``log_time`` and ``header.stamp`` are **epoch** time: the run's
real-time start t0 + t (the nodes learn t0 from the coordinator's START), or in lockstep a
start epoch given by the launcher + t (``smms live`` passes its own clock at the start).

CDR: XCDR1 little-endian (encapsulation ``00 01 00 00``), alignment of each primitive to its
size counted from the end of the encapsulation header, strings as u32 length (with the NUL)
+ bytes + NUL, sequences as u32 count + elements — the encoding of ROS 2's ``rmw`` layers
(written here with :mod:`struct`; tested against ``rosbags`` and ``mcap-ros2-support``).
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from smms.live.ros2_messages import MSG_DEFS, stamp

#: the custom message types of the bags (``.msg`` text)
SMMS_MSGS: dict[str, str] = {
    "smms_msgs/msg/State": ("std_msgs/Header header\nfloat64 t\nstring[] names\n"
                            "uint32[] sizes\nfloat64[] data\n"),
    "smms_msgs/msg/Message": ("std_msgs/Header header\nfloat64 t\nstring key\nstring kind\n"
                              "uint32 sender\nuint64 seq\nfloat64 t_send\nint64 step\n"
                              "int32 slave\nfloat64[] x\nfloat64 latency\n"),
    "smms_msgs/msg/Event": ("std_msgs/Header header\nfloat64 t\nstring kind\nint32 agent\n"
                            "int32 slave\nstring info\n"),
    "smms_msgs/msg/Drop": ("std_msgs/Header header\nfloat64 t\nstring key\nstring reason\n"
                           "uint32 size\n"),
}
_DEFS = {**MSG_DEFS, **SMMS_MSGS}
_DEPS = {"std_msgs/msg/Header": ["builtin_interfaces/msg/Time"],
         "sensor_msgs/msg/JointState": ["std_msgs/msg/Header", "builtin_interfaces/msg/Time"],
         **{t: ["std_msgs/msg/Header", "builtin_interfaces/msg/Time"] for t in SMMS_MSGS}}
TOPIC_TYPES = {"joint_states": "sensor_msgs/msg/JointState", "state": "smms_msgs/msg/State",
               "tx": "smms_msgs/msg/Message", "rx": "smms_msgs/msg/Message",
               "events": "smms_msgs/msg/Event", "drops": "smms_msgs/msg/Drop"}


def schema_text(ros_type: str) -> str:
    """The ``ros2msg`` schema of ``ros_type``: its ``.msg`` text and its dependencies'."""
    parts = [_DEFS[ros_type]]
    for dep in _DEPS.get(ros_type, []):
        pkg, _, name = dep.split("/")
        parts.append("=" * 80 + f"\nMSG: {pkg}/{name}\n" + _DEFS[dep])
    return "\n".join(parts)


class Cdr:
    """A little-endian CDR (XCDR1) encoder of the few ROS 2 field kinds used here."""

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")  # CDR_LE encapsulation

    def _align(self, n: int) -> None:
        pad = (-(len(self.buf) - 4)) % n
        self.buf += b"\x00" * pad

    def prim(self, code: str, v: Any) -> Cdr:
        s = struct.Struct("<" + code)
        self._align(s.size)
        self.buf += s.pack(v)
        return self

    def string(self, s: str) -> Cdr:
        b = s.encode() + b"\x00"
        self.prim("I", len(b))
        self.buf += b
        return self

    def strings(self, items: Sequence[str]) -> Cdr:
        self.prim("I", len(items))
        for s in items:
            self.string(s)
        return self

    def array(self, code: str, values) -> Cdr:
        v = np.asarray(values, dtype="<f8" if code == "d" else "<u4").reshape(-1)
        self.prim("I", v.size)
        if v.size:
            self._align(v.dtype.itemsize)
            self.buf += v.tobytes()
        return self

    def header(self, t_epoch: float, frame_id: str = "") -> Cdr:
        sec, nsec = stamp(t_epoch)
        return self.prim("i", sec).prim("I", nsec).string(frame_id)

    def bytes(self) -> bytes:
        return bytes(self.buf)


def joint_state_cdr(t_epoch: float, names: Sequence[str], q, dq, tau) -> bytes:
    """A ``sensor_msgs/msg/JointState`` in CDR."""
    return (Cdr().header(t_epoch).strings(list(names)).array("d", q).array("d", dq)
            .array("d", tau).bytes())


class Ros2Recorder:
    """One node's ROS 2 bag (the :class:`smms.live.recording.Recorder` interface: ``state``,
    ``message``, ``event``, ``drop``, ``close``, ``counts``, ``recording``).

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file (created or overwritten).
    node : str
        Node name (the topic prefix).
    state_fields : mapping, optional
        ``{name: size}`` of the state arrays; with ``q``, ``dq`` and ``tau`` a
        ``/<node>/joint_states`` channel is written too.
    epoch : float, optional
        Epoch seconds of run time 0 (``log_time`` = epoch + t); settable later
        (:attr:`epoch`, e.g. once the real-time START is known). Default 0.
    joint_names : sequence of str, optional
        ``JointState.name`` (default ``joint1`` … ``jointn``).
    """

    def __init__(self, path: str | Path, node: str, *,
                 state_fields: Mapping[str, int] | None = None, epoch: float | None = None,
                 joint_names: Sequence[str] | None = None, log_dt: float | None = None) -> None:
        from mcap.writer import Writer

        from smms.live.recording import topic

        self.path, self.node = Path(path), node
        self.epoch = float(epoch or 0.0)
        self.state_fields = dict(state_fields or {})
        n = self.state_fields.get("q", 0)
        self.joint_names = list(joint_names) if joint_names else \
            [f"joint{j + 1}" for j in range(n)]
        self._lock = threading.Lock()
        self._fh = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._fh)
        self._writer.start(profile="ros2", library="smms")
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.counts: dict[str, int] = {}
        whats = ["tx", "rx", "events", "drops"]
        if state_fields is not None:
            whats = ["state", *whats]
            if {"q", "dq", "tau"} <= set(self.state_fields):
                whats = ["joint_states", *whats]
        schema_ids: dict[str, int] = {}
        for what in whats:
            typ = TOPIC_TYPES[what]
            if typ not in schema_ids:
                schema_ids[typ] = self._writer.register_schema(
                    name=typ, encoding="ros2msg", data=schema_text(typ).encode())
            tp = f"/{node}/joint_states" if what == "joint_states" else topic(node, what)
            cid = self._writer.register_channel(topic=tp, message_encoding="cdr",
                                                schema_id=schema_ids[typ])
            self._channels[what] = cid
            self._seq[cid] = 0
            self.counts[tp] = 0
        self._closed = False
        self.recording = True
        self.suppressed = 0

    def _write(self, what: str, t: float, data: bytes) -> None:
        with self._lock:
            if self._closed:
                return
            if not self.recording:
                self.suppressed += 1
                return
            cid = self._channels[what]
            sec, ns = stamp(self.epoch + t)
            self._writer.add_message(channel_id=cid, log_time=max(sec * 10**9 + ns, 0),
                                     data=data, publish_time=time.time_ns(),
                                     sequence=self._seq[cid])
            self._seq[cid] += 1
            self.counts[f"/{self.node}/{what}"] += 1

    def state(self, t: float, values: Mapping[str, Sequence[float] | np.ndarray],
              *, force: bool = False) -> bool:
        """Record the state arrays at run time ``t`` (and the JointState); returns True."""
        if "state" not in self._channels:
            raise ValueError("recorder: no state_fields were given, cannot record state")
        if set(values) != set(self.state_fields):
            raise ValueError(f"recorder state: fields {sorted(values)} differ from "
                             f"state_fields {sorted(self.state_fields)}")
        names = list(self.state_fields)
        arrs = [np.asarray(values[f], dtype=float).reshape(-1) for f in names]
        te = self.epoch + t
        data = (Cdr().header(te).prim("d", float(t)).strings(names)
                .array("I", [a.size for a in arrs]).array("d", np.concatenate(arrs)).bytes())
        self._write("state", t, data)
        if "joint_states" in self._channels:
            self._write("joint_states", t, joint_state_cdr(
                te, self.joint_names, values["q"], values["dq"], values["tau"]))
        return True

    def message(self, direction: str, t: float, key: str, msg, *,
                latency: float | None = None) -> None:
        """A :class:`~smms.live.messages.Message` sent (``tx``) or received (``rx``)."""
        if direction not in ("tx", "rx"):
            raise ValueError(f"recorder message direction {direction!r}: must be tx or rx")
        lat = math.nan if latency is None else float(latency)
        data = (Cdr().header(self.epoch + t).prim("d", float(t)).string(key)
                .string(msg.kind.name.lower()).prim("I", int(msg.sender))
                .prim("Q", int(msg.seq)).prim("d", float(msg.t_send)).prim("q", int(msg.step))
                .prim("i", int(msg.slave)).array("d", msg.x).prim("d", lat).bytes())
        self._write(direction, t, data)

    def event(self, t: float, kind: str, *, agent: int = -1, slave: int = -1,
              info: str = "") -> None:
        data = (Cdr().header(self.epoch + t).prim("d", float(t)).string(kind)
                .prim("i", int(agent)).prim("i", int(slave)).string(info).bytes())
        self._write("events", t, data)

    def drop(self, t: float, key: str, reason: str, size: int = 0) -> None:
        data = (Cdr().header(self.epoch + t).prim("d", float(t)).string(key)
                .string(str(reason)).prim("I", int(size)).bytes())
        self._write("drops", t, data)

    def close(self) -> None:
        """Finish the file (summary, statistics, index) and close it; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.finish()
            self._fh.close()

    def __enter__(self) -> Ros2Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_bag_metadata(directory: str | Path, *, distro: str = "humble") -> Path:
    """Write ``metadata.yaml`` (rosbag2 format version 5) for the ROS 2 ``.mcap`` files in
    ``directory``, so that the directory is one ROS 2 bag (``ros2 bag info DIR``,
    ``rosbags``); the file is JSON, which is YAML. Returns its path.

    Raises
    ------
    ValueError
        If the directory holds no ``.mcap`` file of the ``ros2`` profile.
    """
    import json

    from mcap.reader import make_reader

    directory = Path(directory)
    files, topics = [], {}
    for p in sorted(directory.glob("*.mcap")):
        with open(p, "rb") as fh:
            rd = make_reader(fh)
            if rd.get_header().profile != "ros2":
                continue
            s = rd.get_summary()
        st = s.statistics
        files.append({"path": p.name, "starting_time": {
            "nanoseconds_since_epoch": int(st.message_start_time)},
            "duration": {"nanoseconds": int(st.message_end_time - st.message_start_time)},
            "message_count": int(st.message_count)})
        for cid, ch in s.channels.items():
            t = topics.setdefault(ch.topic, {"topic_metadata": {
                "name": ch.topic, "type": s.schemas[ch.schema_id].name,
                "serialization_format": "cdr", "offered_qos_profiles": ""},
                "message_count": 0})
            t["message_count"] += int(st.channel_message_counts.get(cid, 0))
    if not files:
        raise ValueError(f"ROS 2 bag {directory}: no .mcap file of the ros2 profile")
    timed = [f for f in files if f["message_count"]] or files  # an empty file has no times
    start = min(f["starting_time"]["nanoseconds_since_epoch"] for f in timed)
    end = max(f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"]
              for f in timed)
    meta = {"rosbag2_bagfile_information": {
        "version": 5, "storage_identifier": "mcap",
        "relative_file_paths": [f["path"] for f in files],
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f["message_count"] for f in files),
        "topics_with_message_count": list(topics.values()),
        "compression_format": "", "compression_mode": "", "files": files,
        "ros_distro": distro}}
    out = directory / "metadata.yaml"
    out.write_text(json.dumps(meta, indent=1) + "\n")
    return out
