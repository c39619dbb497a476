r"""MCAP recording of a run, with JSON-schema channels that Foxglove and PlotJuggler open.

Channel layout (one file per node; an offline run writes the same topics for every agent, so
offline and live files open side by side). ``<node>`` is ``master``, ``slave1`` … ``slaveN``,
``gateway``, ``netem``:

=====================  ==================  ==================================================
topic                  schema              fields
=====================  ==================  ==================================================
``/<node>/state``      ``smms.State``      ``t`` and one float array per named state
                                           (caller's names, e.g. ``q``, ``dq``, ``x``)
``/<node>/tx``         ``smms.Message``    a message sent: ``t``, ``key``, ``kind``, ``sender``,
                                           ``seq``, ``t_send``, ``step``, ``slave``, ``x``
``/<node>/rx``         ``smms.Message``    a message received: as tx plus ``latency`` (t − t_send)
``/<node>/events``     ``smms.Event``      ``t``, ``kind`` (``control``, ``forward``, ``backward``,
                                           ``absent``, ``rejoin``…), ``agent``, ``slave``, ``info``
``/<node>/drops``      ``smms.Drop``       ``t``, ``key``, ``reason`` (a messages.Reject value, or a
                                           netem fault), ``size``
=====================  ==================  ==================================================

Times: every record's MCAP ``log_time`` is the run time t in nanoseconds (t = 0 at the start of
the run, virtual time in lockstep and offline runs), so files from different runs align on
Foxglove's timeline; ``publish_time`` is the wall clock (ns since the epoch) when written.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

_NUM_ARRAY = {"type": "array", "items": {"type": "number"}}
SCHEMAS: dict[str, dict] = {
    "smms.Message": {
        "type": "object",
        "properties": {
            "t": {"type": "number"}, "key": {"type": "string"}, "kind": {"type": "string"},
            "sender": {"type": "integer"}, "seq": {"type": "integer"},
            "t_send": {"type": "number"}, "step": {"type": "integer"},
            "slave": {"type": "integer"}, "x": _NUM_ARRAY, "latency": {"type": "number"},
        },
        "required": ["t", "key", "kind", "sender", "seq", "t_send"],
    },
    "smms.Event": {
        "type": "object",
        "properties": {"t": {"type": "number"}, "kind": {"type": "string"},
                       "agent": {"type": "integer"}, "slave": {"type": "integer"},
                       "info": {"type": "string"}},
        "required": ["t", "kind"],
    },
    "smms.Drop": {
        "type": "object",
        "properties": {"t": {"type": "number"}, "key": {"type": "string"},
                       "reason": {"type": "string"}, "size": {"type": "integer"}},
        "required": ["t", "key", "reason"],
    },
}
TOPIC_SCHEMA = {"tx": "smms.Message", "rx": "smms.Message", "events": "smms.Event",
                "drops": "smms.Drop"}


def topic(node: str, what: str) -> str:
    """``/<node>/<what>`` with ``what`` one of state, tx, rx, events, drops."""
    if what not in ("state", *TOPIC_SCHEMA):
        raise ValueError(f"recording topic {what!r}: must be state, tx, rx, events or drops")
    if not node or "/" in node:
        raise ValueError(f"recording node name {node!r}: must be non-empty without '/'")
    return f"/{node}/{what}"


def state_schema(fields: Mapping[str, int]) -> dict:
    """JSON schema of a ``/<node>/state`` record with the named float arrays."""
    props: dict[str, Any] = {"t": {"type": "number"}}
    for name, size in fields.items():
        props[name] = {**_NUM_ARRAY, "minItems": int(size), "maxItems": int(size)}
    return {"type": "object", "properties": props, "required": ["t", *fields]}


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def message_record(t: float, key: str, msg, latency: float | None = None) -> dict:
    """The record of a :class:`~smms.live.messages.Message` on a ``tx``/``rx`` channel (the
    layout of the ``smms.Message`` schema; ``latency`` for received messages, non-finite
    written as null) — shared by the recordings and the Foxglove live view."""
    rec = {"t": float(t), "key": key, "kind": msg.kind.name.lower(), "sender": msg.sender,
           "seq": msg.seq, "t_send": msg.t_send, "step": msg.step, "slave": msg.slave,
           "x": [float(a) for a in msg.x]}
    if latency is not None:
        rec["latency"] = _finite(float(latency))
    return rec


class Recorder:
    """Writes one node's MCAP file (thread-safe; context manager, :meth:`close` flushes).

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file (created or overwritten).
    node : str
        Node name (the topic prefix).
    state_fields : mapping, optional
        ``{name: size}`` of the state arrays :meth:`state` will record.
    log_dt : float, optional
        If given, :meth:`state` records at most one sample per ``log_dt`` of run time.

    Attributes
    ----------
    recording : bool
        While False nothing is written (the console's ``record`` command); the file stays a
        valid MCAP and :meth:`close` finishes it as always. ``suppressed`` counts the
        messages not written.
    """

    def __init__(self, path: str | Path, node: str, *,
                 state_fields: Mapping[str, int] | None = None,
                 log_dt: float | None = None) -> None:
        from mcap.writer import Writer

        self.path = Path(path)
        self.node = node
        self.log_dt = log_dt
        self._next_state = -math.inf
        self._lock = threading.Lock()
        self._fh = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._fh)
        self._writer.start(profile="", library="smms")
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.counts: dict[str, int] = {}
        self.state_fields = dict(state_fields or {})
        if state_fields is not None:
            self._add_channel("state", "smms.State", state_schema(self.state_fields))
        for what, name in TOPIC_SCHEMA.items():
            self._add_channel(what, name, SCHEMAS[name])
        self._closed = False
        self.recording = True
        self.suppressed = 0

    def _add_channel(self, what: str, schema_name: str, schema: dict) -> None:
        sid = self._writer.register_schema(name=schema_name, encoding="jsonschema",
                                           data=json.dumps(schema).encode())
        cid = self._writer.register_channel(topic=topic(self.node, what),
                                            message_encoding="json", schema_id=sid)
        self._channels[what] = cid
        self._seq[cid] = 0
        self.counts[topic(self.node, what)] = 0

    def _write(self, what: str, t: float, record: dict) -> None:
        data = json.dumps(record, separators=(",", ":")).encode()
        with self._lock:
            if self._closed:
                return
            if not self.recording:
                self.suppressed += 1
                return
            cid = self._channels[what]
            self._writer.add_message(channel_id=cid, log_time=max(int(round(t * 1e9)), 0),
                                     data=data, publish_time=time.time_ns(),
                                     sequence=self._seq[cid])
            self._seq[cid] += 1
            self.counts[topic(self.node, what)] += 1

    def state(self, t: float, values: Mapping[str, Sequence[float] | np.ndarray],
              *, force: bool = False) -> bool:
        """Record the node's state at run time ``t`` (subsampled to ``log_dt`` unless
        ``force``); returns True if written. Names must be the ``state_fields``."""
        if "state" not in self._channels:
            raise ValueError("recorder: no state_fields were given, cannot record state")
        if set(values) != set(self.state_fields):
            raise ValueError(f"recorder state: fields {sorted(values)} differ from "
                             f"state_fields {sorted(self.state_fields)}")
        if not force and self.log_dt is not None:
            if t < self._next_state - 1e-12:
                return False
            self._next_state = t + self.log_dt
        rec: dict[str, Any] = {"t": float(t)}
        for name, v in values.items():
            rec[name] = [float(a) for a in np.asarray(v, dtype=float).reshape(-1)]
        self._write("state", t, rec)
        return True

    def message(self, direction: str, t: float, key: str, msg, *,
                latency: float | None = None) -> None:
        """Record a :class:`~smms.live.messages.Message` sent (``tx``) or received (``rx``)
        at run time ``t``."""
        if direction not in ("tx", "rx"):
            raise ValueError(f"recorder message direction {direction!r}: must be tx or rx")
        self._write(direction, t, message_record(t, key, msg, latency))

    def event(self, t: float, kind: str, *, agent: int = -1, slave: int = -1,
              info: str = "") -> None:
        """Record an event (a control update, a transmission, a slave absent/rejoin…)."""
        self._write("events", t, {"t": float(t), "kind": kind, "agent": int(agent),
                                  "slave": int(slave), "info": info})

    def drop(self, t: float, key: str, reason: str, size: int = 0) -> None:
        """Record a dropped packet and why."""
        self._write("drops", t, {"t": float(t), "key": key, "reason": str(reason),
                                 "size": int(size)})

    def flush(self) -> None:
        """Write the chunk in progress and flush the file (a node's checkpoint, every second:
        a killed node's file then holds everything up to about its last second, readable
        with :func:`read_partial_counts`)."""
        with self._lock:
            if not self._closed:
                self._writer.flush()

    def close(self) -> None:
        """Finish the file (summary, statistics, index) and close it; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.finish()
            self._fh.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _summary(path: str | Path):
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
    except OSError as exc:
        raise ValueError(f"MCAP file {path}: cannot read: {exc.strerror}") from None
    except Exception as exc:  # noqa: BLE001 - mcap raises its own error types
        raise ValueError(f"MCAP file {path}: no summary (not finished?): {exc}") from None
    if summary is None:
        raise ValueError(f"MCAP file {path}: no summary (not finished?)")
    return summary


def read_counts(path: str | Path) -> dict[str, int]:
    """``{topic: message count}`` of an MCAP file (from its summary statistics)."""
    summary = _summary(path)
    if summary.statistics is None:
        raise ValueError(f"MCAP file {path}: no statistics in its summary")
    counts = summary.statistics.channel_message_counts
    return {ch.topic: int(counts.get(cid, 0)) for cid, ch in summary.channels.items()}


def read_partial_counts(path: str | Path) -> dict[str, int]:
    """``{topic: message count}`` of an MCAP file that may be unfinished (a node killed
    mid-run): its records are read in order up to the last complete one."""
    from mcap.stream_reader import StreamReader

    channels: dict[int, str] = {}
    counts: dict[str, int] = {}
    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(fh, emit_chunks=False).records:
                name = type(rec).__name__
                if name == "Channel":
                    channels[rec.id] = rec.topic
                    counts.setdefault(rec.topic, 0)
                elif name == "Message" and rec.channel_id in channels:
                    counts[channels[rec.channel_id]] += 1
        except Exception:  # noqa: BLE001 - the torn end of a killed node's file
            pass
    return counts


def read_schemas(path: str | Path) -> dict[str, str]:
    """``{topic: schema name}`` of an MCAP file."""
    summary = _summary(path)
    return {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}


def iter_records(path: str | Path, topics: Sequence[str] | None = None
                 ) -> Iterator[tuple[str, int, dict]]:
    """Yield ``(topic, log_time_ns, record)`` of an MCAP file in log-time order."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        reader = make_reader(fh)
        for _schema, channel, message in reader.iter_messages(
                topics=list(topics) if topics is not None else None, log_time_order=True):
            yield channel.topic, message.log_time, json.loads(message.data)


class _JsonFile:
    """Channels registered on first use and JSON records of one MCAP writer (the offline
    layout of :func:`write_result_mcap`)."""

    def __init__(self, writer, sizes: Mapping[str, int]) -> None:
        self.w, self.sizes = writer, sizes
        self.schema_ids: dict[str, int] = {}
        self.chans: dict[str, int] = {}
        self.seqs: dict[int, int] = {}

    def channel(self, node: str, what: str) -> int:
        tp = topic(node, what)
        if tp in self.chans:
            return self.chans[tp]
        name = "smms.State" if what == "state" else TOPIC_SCHEMA[what]
        if name not in self.schema_ids:
            schema = state_schema(self.sizes) if what == "state" else SCHEMAS[name]
            self.schema_ids[name] = self.w.register_schema(
                name=name, encoding="jsonschema", data=json.dumps(schema).encode())
        cid = self.w.register_channel(topic=tp, message_encoding="json",
                                      schema_id=self.schema_ids[name])
        self.chans[tp] = cid
        self.seqs[cid] = 0
        return cid

    def put(self, node: str, what: str, t: float, rec: dict) -> None:
        cid = self.channel(node, what)
        self.w.add_message(channel_id=cid, log_time=max(int(round(t * 1e9)), 0),
                           data=json.dumps(rec, separators=(",", ":")).encode(),
                           publish_time=time.time_ns(), sequence=self.seqs[cid])
        self.seqs[cid] += 1


def _result_states(result, out: _JsonFile, names: dict[int, str]) -> None:
    """``/<node>/state`` of every logged row of ``result``."""
    for r, t in enumerate(result.t):
        for a, k in enumerate(result.log_agents):
            rec: dict[str, Any] = {"t": float(t)}
            for f, arr in (("q", result.q), ("dq", result.dq), ("x", result.x),
                           ("dx", result.dx), ("theta_hat", result.theta_hat),
                           ("tau", result.tau)):
                rec[f] = [_finite(float(v)) for v in arr[r, a]]
            out.put(names[int(k)], "state", float(t), rec)


def _result_events(result, out: _JsonFile) -> None:
    """``/<node>/events`` and the ``tx`` records of the transmissions, from the event log."""
    from smms.result import agent_name

    ev = result.events
    dt = result.summary["dt"]
    count = {"forward": 0, "backward": 0}
    for t, agent, kind, slave in zip(ev["t"], ev["agent"], ev["kind"], ev["slave"],
                                     strict=True):
        t, agent, kind, slave = float(t), int(agent), int(kind), int(slave)
        if kind == 0:
            node = "master" if agent == 0 else f"slave{agent}"
            out.put(node, "events", t, {"t": t, "kind": "control", "agent": agent,
                                        "slave": -1, "info": agent_name(agent)})
        elif kind == 1:
            out.put("master", "events", t, {"t": t, "kind": "forward", "agent": 0,
                                            "slave": -1, "info": ""})
            out.put("master", "tx", t, {"t": t, "key": "smms/offline/m/x", "kind": "master",
                                        "sender": 0, "seq": count["forward"], "t_send": t,
                                        "step": int(round(t / dt)), "slave": -1, "x": []})
            count["forward"] += 1
        else:
            s0 = slave - 1 if slave > 0 else -2
            out.put("gateway", "events", t, {"t": t, "kind": "backward", "agent": -1,
                                             "slave": s0, "info": ""})
            out.put("gateway", "tx", t, {"t": t, "key": "smms/offline/gw/pick", "kind": "pick",
                                         "sender": 0xFFFF0000, "seq": count["backward"],
                                         "t_send": t, "step": int(round(t / dt)),
                                         "slave": s0, "x": []})
            count["backward"] += 1


def write_result_mcap(result, path: str | Path) -> Path:
    """Write an offline run (a :class:`smms.result.Result` of ``smms run``) as one MCAP file
    in the live layout, so offline and live runs open side by side (``smms run --mcap``).

    Topics: ``/master/state`` and ``/slave<i>/state`` of the logged agents (fields ``q``,
    ``dq``, ``x``, ``dx``, ``theta_hat``, ``tau``, as the live nodes record them);
    ``/<node>/events`` from the result's event log (``control`` per agent, ``forward`` on the
    master, ``backward`` on the gateway with the picked slave, 0-based as live); ``/master/tx``
    and ``/gateway/tx`` for the transmissions (key ``smms/offline/…``, ``seq`` the
    transmission's index, ``x`` empty: the event log has no values). ``log_time`` is the run
    time, as in the live files.

    Returns
    -------
    Path
    """
    from mcap.writer import Writer

    path = Path(path)
    n = result.q.shape[2] if result.q.ndim == 3 else 0
    p = result.theta_hat.shape[2] if result.theta_hat.ndim == 3 else 0
    sizes = {"q": n, "dq": n, "x": n, "dx": n, "theta_hat": p, "tau": n}
    names = {int(k): ("master" if int(k) == 0 else f"slave{int(k)}")
             for k in result.log_agents}
    N = int(result.summary["N"])
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="smms")
        out = _JsonFile(w, sizes)
        for node in ["master", *[f"slave{i}" for i in range(1, N + 1)], "gateway"]:
            for what in ("state", "tx", "events") if node in names.values() else \
                    (("tx", "events") if node in ("master", "gateway") else ("events",)):
                out.channel(node, what)
        _result_states(result, out, names)
        _result_events(result, out)
        w.finish()
    return path
