r"""The ROS 2 bridge: a live run's arms on ROS 2 topics over DDS (Cyclone DDS), and a ROS 2
operator (a haptic device or teleop node) driving the master.

ROS 2 itself is not needed: the bridge speaks DDS with ROS 2's naming and types
(:mod:`smms.live.ros2_messages`), so a stock ROS 2 node on the same ``ROS_DOMAIN_ID`` lists
and echoes the topics (``ros2 topic echo /smms/<run>/master/joint_states``):

==========================================  ==========  =====================================
ROS 2 topic (DDS ``rt/…``), type            direction   content
==========================================  ==========  =====================================
``/smms/<run>/<agent>/joint_states``,       published   agent = ``master``, ``slave1`` …: q
``sensor_msgs/msg/JointState``                          (position), q̇ (velocity), τ (effort)
``/smms/<run>/virtual_states``,             published   x_k of every agent (eq. (4)); dims
``std_msgs/msg/Float64MultiArray``                      (``agent`` A, ``joint`` n)
``/smms/<run>/sync_errors``,                published   e_i = q_m − (q_si − γ_i); dims
``std_msgs/msg/Float64MultiArray``                      (``slave`` N, ``joint`` n)
``/smms/<run>/master/operator``,            subscribed  ``effort`` = the operator force f_m
``sensor_msgs/msg/JointState``                          (eq. (1))
==========================================  ==========  =====================================

Every message is at a log step n of the run (``log_dt``): ``header.stamp`` = t0 + n·dt in
real time (t0 the run's start, epoch seconds), n·dt in lockstep (virtual time, as a ROS 2
``/clock`` would give). ``name`` holds the robot description's joint names (``joint1`` … for
the planar arm). The two arrays are published once every agent's state of a log step has
arrived (row-major; ``layout.dim`` labels ``agent``/``slave`` and ``joint``).

QoS: states and arrays with ROS 2's sensor-data profile (best effort, keep last 5,
volatile); the operator reader is best effort too, which matches both best-effort and
reliable (the ROS 2 default) publishers. A late state is never queued behind newer ones.

The operator force goes from the bridge to the master over Zenoh (``smms/<run>/ros/operator``,
authenticated); the master clips it and zeroes it after a watchdog (:mod:`smms.live.ros2_link`).
A JointState whose ``effort`` is not n finite numbers is refused here (counted).

Domain: ``ROS_DOMAIN_ID`` (default 0) as ROS 2 reads it; Cyclone DDS's own configuration
(``CYCLONEDDS_URI``: interfaces, peers, multicast) applies unchanged, as for a ROS 2 node.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from typing import Any

import numpy as np

from smms.live.ros2_link import OperatorPublisher, check_state, state_key
from smms.live.ros2_messages import (
    dds_topic,
    dds_types,
    joint_state,
    multi_array,
    ros_topic,
    sensor_qos,
)

DOMAIN_ENV = "ROS_DOMAIN_ID"
MAX_DOMAIN = 232  # ROS 2's largest domain id on Linux (ports 7400 + 250·id + … < 65536)


def domain_id(value: str | int | None = None) -> int:
    """The DDS domain: ``value``, else ``$ROS_DOMAIN_ID``, else 0.

    Raises
    ------
    ValueError
        Naming the variable (or ``--ros2-domain``) if it is not an integer in 0..232.
    """
    where = "--ros2-domain"
    if value is None:
        value = os.environ.get(DOMAIN_ENV, "").strip() or "0"
        where = f"${DOMAIN_ENV}"
    try:
        d = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where} {value!r}: not an integer") from None
    if not 0 <= d <= MAX_DOMAIN:
        raise ValueError(f"{where} {d}: must be in 0..{MAX_DOMAIN}")
    return d


def agent_names(N: int) -> list[str]:  # noqa: N803 - the paper's N
    """``["master", "slave1", …, "slaveN"]`` (index k = agent k)."""
    return ["master", *(f"slave{i}" for i in range(1, int(N) + 1))]


def joint_names(sc: Any) -> list[str]:
    """The robot description's joint names, or ``joint1`` … ``jointn``."""
    desc = getattr(getattr(sc, "model", None), "desc", None)
    names = getattr(desc, "joint_names", None)
    if names and len(names) == sc.n:
        return [str(s) for s in names]
    return [f"joint{j + 1}" for j in range(sc.n)]


def topics(sc: Any, run: str) -> dict[str, str]:
    """``{ROS 2 topic: ROS 2 type}`` of everything the bridge publishes or subscribes."""
    out = {ros_topic(run, a, "joint_states"): "sensor_msgs/msg/JointState"
           for a in agent_names(sc.N)}
    out[ros_topic(run, "virtual_states")] = "std_msgs/msg/Float64MultiArray"
    out[ros_topic(run, "sync_errors")] = "std_msgs/msg/Float64MultiArray"
    out[ros_topic(run, "master", "operator")] = "sensor_msgs/msg/JointState"
    return out


class Ros2Bridge:
    """The live run ↔ ROS 2 bridge (module table). Context manager; :meth:`close` is
    idempotent.

    Parameters
    ----------
    sc : Scenario
        The run's scenario (N, n, dt, the formation offsets γ).
    run : str
        The run name.
    key : SessionKey
        The run's session key (state packets are authenticated; operator packets signed).
    transport : smms.live.transport.Transport
        An open Zenoh session linked to the nodes (the caller owns it).
    domain : int, optional
        DDS domain (default :func:`domain_id`: ``$ROS_DOMAIN_ID`` or 0).

    Attributes
    ----------
    counts : dict
        Messages written per ROS 2 topic, and ``operator`` forwarded to the master.
    rejected : dict
        ``state`` packets refused (forged, malformed, …) and ``operator`` JointStates refused
        (``effort`` not n finite numbers).
    """

    def __init__(self, sc: Any, run: str, key: Any, transport: Any, *,
                 domain: int | None = None) -> None:
        self.sc, self.run, self.key, self.transport = sc, run, key, transport
        self.domain = domain_id(domain)
        self.N, self.n = int(sc.N), int(sc.n)
        self.agents = agent_names(self.N)
        self.joints = joint_names(sc)
        self.offsets = np.asarray(sc.offsets, dtype=float)
        self.counts: dict[str, int] = dict.fromkeys(topics(sc, run), 0)
        self.counts["operator_forwarded"] = 0
        self.rejected: dict[str, dict[str, int]] = {"state": {}, "operator": {}}
        self._seq: dict[str, int] = {}
        self._pending: dict[int, dict[int, dict[str, np.ndarray]]] = {}
        self._lock = threading.Lock()
        self._closed = False
        self._dp = None
        self._writers: dict[str, Any] = {}
        self._sub = None
        self._reader = None
        self._op_pub: OperatorPublisher | None = None
        self.errors = 0
        self.last_error = ""
        self._queue: deque[bytes] = deque(maxlen=4096)
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._writer_loop, name="ros2 bridge",
                                        daemon=True)

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> Ros2Bridge:
        """Join the DDS domain, create the writers and the operator reader, subscribe to the
        nodes' states.

        Raises
        ------
        ImportError
            Without ``cyclonedds`` (the ``ros2`` extra).
        """
        T = dds_types()
        from cyclonedds.core import Listener
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        qos = sensor_qos()
        self._dp = dp = DomainParticipant(self.domain)
        for tp, typ in topics(self.sc, self.run).items():
            if tp.endswith("/operator"):
                continue
            self._writers[tp] = DataWriter(dp, Topic(dp, dds_topic(tp), T[typ]), qos=qos)
        self._op_pub = OperatorPublisher(self.transport, self.run, self.key)
        op_topic = Topic(dp, dds_topic(ros_topic(self.run, "master", "operator")),
                         T["sensor_msgs/msg/JointState"])
        self._reader = DataReader(dp, op_topic, qos=qos,
                                  listener=Listener(on_data_available=self._on_operator))
        self._thread.start()
        self._sub = self.transport.subscribe_raw(state_key(self.run), self._on_state)
        return self

    def close(self) -> None:
        """Unsubscribe and leave the DDS domain (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closed already
                pass
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(5.0)  # the queued states are written first
        self._writers.clear()
        self._reader = None
        self._dp = None  # the participant (and its entities) are deleted with it

    def __enter__(self) -> Ros2Bridge:
        return self.start() if self._dp is None else self

    def __exit__(self, *exc) -> None:
        self.close()

    def matched(self) -> dict[str, int]:
        """``{topic: DDS readers matched}`` of every published topic, and of the operator
        topic the writers matched by its reader."""
        out = {tp: len(w.get_matched_subscriptions()) for tp, w in self._writers.items()}
        if self._reader is not None:
            out[ros_topic(self.run, "master", "operator")] = \
                len(self._reader.get_matched_publications())
        return out

    def wait_matched(self, timeout: float, topics: list[str] | None = None) -> bool:
        """Wait (at most ``timeout`` s) until each of ``topics`` (default: every published
        one) has a matched peer; True if so."""
        want = list(self._writers) if topics is None else list(topics)
        deadline = time.monotonic() + timeout
        while True:
            m = self.matched()
            if all(m.get(tp, 0) > 0 for tp in want):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)

    def stats(self) -> dict[str, Any]:
        with self._lock:
            return {"domain": self.domain, "counts": dict(self.counts),
                    "rejected": {k: dict(v) for k, v in self.rejected.items()},
                    "errors": self.errors, "last_error": self.last_error}

    def _reject(self, what: str, reason: str) -> None:
        with self._lock:
            r = self.rejected[what]
            r[reason] = r.get(reason, 0) + 1

    # ------------------------------------------------------------------ states → DDS
    def _on_state(self, data: bytes) -> None:
        """A node's state packet (Zenoh's thread): queued for the bridge's writer thread, so
        that DDS never holds up Zenoh. The queue is bounded: the oldest packet goes when it
        is full (``rejected.state.overflow``)."""
        with self._lock:
            if len(self._queue) == self._queue.maxlen:
                self.rejected["state"]["overflow"] = \
                    self.rejected["state"].get("overflow", 0) + 1
            self._queue.append(data)
        self._wake.set()

    def _writer_loop(self) -> None:
        while True:
            self._wake.wait(0.1)
            self._wake.clear()
            with self._lock:
                todo = list(self._queue)
                self._queue.clear()
            for data in todo:
                try:
                    self._forward_state(data)
                except Exception as exc:  # noqa: BLE001 - a bad packet never stops the bridge
                    with self._lock:
                        self.errors += 1
                        self.last_error = f"{type(exc).__name__}: {exc}"
            if self._closed:
                return

    def _forward_state(self, data: bytes) -> None:
        """Authenticate and check a state packet, write the JointStates and, once a log step
        is complete, the two arrays."""
        from smms.live.messages import decode_signed_json
        from smms.live.ros2_link import MAX_PACKET

        obj = decode_signed_json(data, self.key, MAX_PACKET)
        if isinstance(obj, str):
            self._reject("state", obj)
            return
        body = check_state(obj, self.n, self.N + 1)
        if body is None:
            self._reject("state", "malformed")
            return
        with self._lock:
            if body["seq"] <= self._seq.get(body["node"], -1):
                self.rejected["state"]["replayed"] = \
                    self.rejected["state"].get("replayed", 0) + 1
                return
            self._seq[body["node"]] = body["seq"]
        t0 = obj.get("t0")
        t = body["time"] + (float(t0) if isinstance(t0, int | float) else 0.0)
        for k, d in body["agents"].items():
            tp = ros_topic(self.run, self.agents[k], "joint_states")
            self._write(tp, joint_state(t, self.joints, d["q"], d["dq"], d["tau"]))
        self._collect(body["step"], body["agents"], t)

    def _write(self, tp: str, msg: Any) -> None:
        w = self._writers.get(tp)
        if w is None:
            return
        w.write(msg)
        with self._lock:
            self.counts[tp] += 1

    def _collect(self, step: int, agents: dict[int, dict[str, np.ndarray]], t: float) -> None:
        """Hold the states of log step ``step`` until every agent's is there; then publish
        x (A × n) and the sync errors (N × n); older incomplete steps are dropped."""
        with self._lock:
            got = self._pending.setdefault(step, {})
            got.update(agents)
            if len(got) < self.N + 1:
                if len(self._pending) > 64:  # a dead node: never hold more than 64 steps
                    for s in sorted(self._pending)[:-64]:
                        del self._pending[s]
                return
            for s in [s for s in self._pending if s <= step]:
                del self._pending[s]
        x = np.array([got[k]["x"] for k in range(self.N + 1)])
        q = np.array([got[k]["q"] for k in range(self.N + 1)])
        e = q[0] - (q[1:] - self.offsets[1:])
        self._write(ros_topic(self.run, "virtual_states"),
                    multi_array([("agent", self.N + 1), ("joint", self.n)], x.ravel()))
        self._write(ros_topic(self.run, "sync_errors"),
                    multi_array([("slave", self.N), ("joint", self.n)], e.ravel()))

    # ------------------------------------------------------------------ DDS → master
    def _on_operator(self, reader: Any) -> None:
        """JointStates on ``/smms/<run>/master/operator`` (DDS's thread): the effort goes to
        the master as f_m."""
        for s in reader.take(N=64):
            eff = getattr(s, "effort", None)
            if eff is None:  # an invalid-data sample (a writer left)
                continue
            f = [float(v) for v in eff]
            if len(f) != self.n or not all(math.isfinite(v) for v in f):
                self._reject("operator", "bad_effort")
                continue
            st = s.header.stamp
            if self._closed or self._op_pub is None:
                return
            self._op_pub.publish(f, st.sec + st.nanosec * 1e-9)
            with self._lock:
                self.counts["operator_forwarded"] += 1


def start_ros2(live_run: Any, *, domain: int | None = None) -> Ros2Bridge:
    """The bridge of a started :class:`smms.live.run.LiveRun` (``smms live --ros2``), on the
    coordinator's Zenoh session. Close it before the run closes its session.

    Raises
    ------
    ValueError
        If the run has not been started, or ``ROS_DOMAIN_ID`` is invalid.
    ImportError
        Without ``cyclonedds`` (``pip install 'smms[ros2]'``).
    """
    if live_run.tr is None:
        raise ValueError("start_ros2: start the LiveRun first (its session is closed)")
    return Ros2Bridge(live_run.sc, live_run.run_name, live_run.key, live_run.tr,
                      domain=domain).start()


def run_bridge_node(sc: Any, run: str, key: Any, tcfg: Any, *, domain: int | None = None,
                    idle_timeout: float = 60.0, stop: threading.Event | None = None) -> dict:
    """``smms node ros2-bridge``: the bridge in its own process until the run ends (no
    state packet for ``idle_timeout`` s after the first, nothing at all for twice that, or
    ``stop``); returns the bridge's :meth:`~Ros2Bridge.stats`."""
    from smms.live.transport import Transport

    stop = stop if stop is not None else threading.Event()
    with Transport(tcfg) as tr:
        want = len(tcfg.connect)
        if not tr.wait_linked(want, idle_timeout):
            raise TimeoutError(f"--connect: linked to {tr.linked()} of {want} endpoints "
                               f"after {idle_timeout} s")
        with Ros2Bridge(sc, run, key, tr, domain=domain) as br:
            last, total, t_start = time.monotonic(), 0, time.monotonic()
            while not stop.wait(0.1):
                st = br.stats()
                seen = sum(v for k, v in st["counts"].items() if k.endswith("joint_states"))
                if seen != total:
                    last, total = time.monotonic(), seen
                quiet = time.monotonic() - (last if total else t_start)
                if quiet > (idle_timeout if total else 2 * idle_timeout):
                    break
            return br.stats()
