"""MCAP recording (smms.live.recording): files read back with the mcap reader, with the
expected channels, schemas, counts and contents."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

pytest.importorskip("mcap", reason="mcap is not installed (the 'live' extra)")

from smms.live.messages import Kind, Reject, Sender, SessionKey  # noqa: E402
from smms.live.recording import (  # noqa: E402
    Recorder,
    iter_records,
    read_counts,
    read_schemas,
    state_schema,
    topic,
)

KEY = SessionKey(b"r" * 32)


def test_recording_reads_back_with_channels_and_counts(tmp_path):
    path = tmp_path / "slave1.mcap"
    s = Sender(KEY, 1, start_seq=0)
    dt, log_dt, n_steps = 1e-3, 5e-3, 1000
    with Recorder(path, "slave1", state_fields={"q": 2, "dq": 2, "x": 2},
                  log_dt=log_dt) as rec:
        written = 0
        for k in range(n_steps):
            t = k * dt
            q = np.array([np.sin(t), np.cos(t)])
            written += rec.state(t, {"q": q, "dq": -q, "x": 2 * q})
            if k % 20 == 0:
                msg = s.message(Kind.SLAVE, q, t_send=t, step=k, slave=0)
                rec.message("tx", t, "smms/r/s/1/x", msg)
            if k % 50 == 0:
                m = s.message(Kind.MASTER, q, t_send=t - 0.01, step=k)
                rec.message("rx", t, "smms/r/net/m/x", m, latency=0.01)
                rec.event(t, "control", agent=1)
            if k == 500:
                rec.drop(t, "smms/r/net/m/x", Reject.FORGED.value, 92)
    assert written == n_steps * dt / log_dt
    counts = read_counts(path)
    assert counts == {"/slave1/state": 200, "/slave1/tx": 50, "/slave1/rx": 20,
                      "/slave1/events": 20, "/slave1/drops": 1}
    assert read_schemas(path) == {"/slave1/state": "smms.State", "/slave1/tx": "smms.Message",
                                  "/slave1/rx": "smms.Message", "/slave1/events": "smms.Event",
                                  "/slave1/drops": "smms.Drop"}
    states = [(lt, r) for tp, lt, r in iter_records(path, ["/slave1/state"])]
    assert [lt for lt, _ in states] == [round(k * log_dt * 1e9) for k in range(200)]
    t3 = states[3][1]["t"]
    assert states[3][1]["q"] == pytest.approx([np.sin(t3), np.cos(t3)])
    rx = [r for _, _, r in iter_records(path, ["/slave1/rx"])]
    assert rx[1]["kind"] == "master" and rx[1]["step"] == 50 and rx[1]["latency"] == 0.01
    (drop,) = [r for _, _, r in iter_records(path, ["/slave1/drops"])]
    assert drop == {"t": 0.5, "key": "smms/r/net/m/x", "reason": "forged", "size": 92}
    logs = [lt for _, lt, _ in iter_records(path)]
    assert logs == sorted(logs)


def test_state_schema_is_valid_json_schema_shape():
    sch = state_schema({"q": 7, "theta_hat": 70})
    assert sch["required"] == ["t", "q", "theta_hat"]
    assert sch["properties"]["q"]["maxItems"] == 7
    json.dumps(sch)


def test_recorder_is_thread_safe_and_idempotent_close(tmp_path):
    path = tmp_path / "gw.mcap"
    rec = Recorder(path, "gateway")
    s = Sender(KEY, 0xFFFF0000, start_seq=0)

    def work(j):
        for k in range(250):
            rec.message("tx", k * 1e-3, "smms/r/gw/pick", s.message(Kind.PICK, np.ones(2),
                                                                   step=k, slave=j))

    threads = [threading.Thread(target=work, args=(j,)) for j in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(10)
    rec.close()
    rec.close()
    rec.event(1.0, "late")  # after close: ignored, not an error
    counts = read_counts(path)
    assert counts["/gateway/tx"] == 1000 and "/gateway/state" not in counts
    seqs = sorted(r["seq"] for _, _, r in iter_records(path, ["/gateway/tx"]))
    assert seqs == list(range(1000))


def test_recorder_validation(tmp_path):
    rec = Recorder(tmp_path / "m.mcap", "master", state_fields={"q": 2})
    with pytest.raises(ValueError, match="differ from state_fields"):
        rec.state(0.0, {"q": [0, 0], "dq": [0, 0]})
    with pytest.raises(ValueError, match="direction"):
        rec.message("up", 0.0, "k", Sender(KEY, 0).message(Kind.HEARTBEAT))
    rec.close()
    with pytest.raises(ValueError, match="no state_fields"):
        Recorder(tmp_path / "n.mcap", "netem").state(0.0, {})
    with pytest.raises(ValueError, match="node name"):
        topic("a/b", "tx")
    with pytest.raises(ValueError, match="bad.mcap: (no summary|cannot read)"):
        (tmp_path / "bad.mcap").write_bytes(b"\x89MCAP0\r\n")
        read_counts(tmp_path / "bad.mcap")
