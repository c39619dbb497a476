"""Wire format of the live runtime: round trips, and every kind of bad packet rejected,
counted, never raised (smms.live.messages)."""

from __future__ import annotations

import os
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smms.live.messages import (
    HEADER_SIZE,
    KIND_FIELDS,
    MAC_SIZE,
    Kind,
    Message,
    Receiver,
    Reject,
    ReplayWindow,
    Sender,
    SessionKey,
    decode,
    encode,
    generate_key,
    load_key,
    peek,
    write_key,
)

KEY = SessionKey(bytes(range(32)))
OTHER = SessionKey(bytes(range(1, 33)))

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
u32 = st.integers(0, 2**32 - 1)


@st.composite
def messages(draw):
    kind = draw(st.sampled_from(list(Kind)))
    n = 0 if kind in (Kind.HEARTBEAT, Kind.CONTROL) else draw(st.integers(0, 12))
    x = np.array(draw(st.lists(finite, min_size=n, max_size=n)), dtype=float)
    f = {}
    names = dict(KIND_FIELDS[kind])
    if "step" in names:
        f["step"] = draw(st.integers(-2**63, 2**63 - 1))
    if "slave" in names:
        f["slave"] = draw(st.integers(-2**31, 2**31 - 1))
    if "instant" in names:
        f["instant"] = draw(st.integers(-2**63, 2**63 - 1))
    if "command" in names:
        f["command"] = draw(st.integers(0, 255))
        f["sent"] = draw(st.integers(0, 2**64 - 1))
        f["received"] = draw(st.integers(0, 2**64 - 1))
    return Message(kind, draw(u32), draw(st.integers(0, 2**64 - 1)), draw(finite), x, **f)


def _same(a: Message, b: Message) -> None:
    assert (a.kind, a.sender, a.seq, a.t_send) == (b.kind, b.sender, b.seq, b.t_send)
    np.testing.assert_array_equal(a.x, b.x)
    for name, _ in KIND_FIELDS[a.kind]:
        assert getattr(a, name) == getattr(b, name), name


@given(messages())
@settings(max_examples=300, deadline=None)
def test_round_trip(msg):
    data = encode(msg, KEY)
    assert len(data) == HEADER_SIZE + 8 * msg.x.size + struct.calcsize(
        "<" + "".join(c for _, c in KIND_FIELDS[msg.kind])) + MAC_SIZE
    out = decode(data, KEY)
    assert isinstance(out, Message)
    _same(msg, out)


@given(messages(), st.data())
@settings(max_examples=300, deadline=None)
def test_any_single_bit_flip_is_rejected(msg, data):
    raw = bytearray(encode(msg, KEY))
    bit = data.draw(st.integers(0, 8 * len(raw) - 1))
    raw[bit // 8] ^= 1 << (bit % 8)
    assert isinstance(decode(bytes(raw), KEY), Reject)


@given(st.binary(max_size=400))
@settings(max_examples=500, deadline=None)
def test_random_bytes_never_raise_and_are_counted(blob):
    r = Receiver(KEY, max_age=1.0)
    res = r.accept(blob)
    assert isinstance(res, Reject)
    assert r.total_rejected == 1 and r.accepted == 0


@given(messages(), st.integers(0, 400))
@settings(max_examples=200, deadline=None)
def test_every_truncation_is_rejected(msg, cut):
    raw = encode(msg, KEY)
    cut = min(cut, len(raw) - 1)
    res = decode(raw[:cut], KEY)
    assert res in (Reject.TRUNCATED, Reject.MALFORMED)
    if cut < HEADER_SIZE:
        assert res is Reject.TRUNCATED


def test_each_rejection_reason_is_typed_and_counted():
    s = Sender(KEY, 7, clock=lambda: 100.0, start_seq=10)
    r = Receiver(KEY, max_age=0.5, clock=lambda: 100.2)
    _, good = s.encode(Kind.SLAVE, np.array([1.0, -2.0]), step=3, slave=1)
    assert isinstance(r.accept(good), Message)
    assert r.accept(good) is Reject.REPLAYED                                    # same seq again
    assert r.accept(good[:20]) is Reject.TRUNCATED                              # cut header
    assert r.accept(good[:-1]) is Reject.TRUNCATED                              # cut MAC
    assert r.accept(good + b"\0") is Reject.MALFORMED                           # trailing byte
    assert r.accept(b"XXXX" + good[4:]) is Reject.BAD_MAGIC
    assert r.accept(good[:4] + b"\x09" + good[5:]) is Reject.BAD_VERSION
    _, forged = Sender(OTHER, 7, start_seq=99).encode(Kind.SLAVE, np.array([5.0, 5.0]))
    assert r.accept(forged) is Reject.FORGED                                    # wrong key
    _, old = s.encode(Kind.SLAVE, np.array([0.0, 0.0]), t_send=99.0)
    assert r.accept(old) is Reject.STALE                                        # 1.2 s old
    bad_kind = bytearray(good)
    bad_kind[5] = 99
    assert r.accept(bytes(bad_kind)) is Reject.MALFORMED
    wrong_len = bytearray(good)
    wrong_len[6] = 3  # n = 3 but the payload holds 2 values
    assert r.accept(bytes(wrong_len)) is Reject.MALFORMED
    assert r.accept(12345) is Reject.MALFORMED  # not even bytes
    st_ = r.stats()
    assert st_["accepted"] == 1
    assert st_ == {"accepted": 1, "truncated": 2, "bad_magic": 1, "bad_version": 1,
                   "malformed": 4, "forged": 1, "misrouted": 0, "stale": 1, "replayed": 1}


def test_non_finite_payload_under_a_valid_mac_is_malformed():
    raw = bytearray(encode(Message(Kind.MASTER, 0, 1, 0.0, np.array([1.0])), KEY))
    raw[HEADER_SIZE:HEADER_SIZE + 8] = struct.pack("<d", float("nan"))
    body = bytes(raw[:-MAC_SIZE])
    assert decode(body + KEY.mac(body), KEY) is Reject.MALFORMED
    with pytest.raises(ValueError, match="non-finite"):
        encode(Message(Kind.MASTER, 0, 1, 0.0, np.array([np.inf])), KEY)


def test_forged_packet_does_not_advance_the_replay_window():
    s = Sender(KEY, 3, start_seq=1000)
    r = Receiver(KEY)
    # a forger guesses a huge sequence number: it must not push seq 1000 out of the window
    forged = bytearray(Sender(OTHER, 3, start_seq=10**9).encode(Kind.HEARTBEAT)[1])
    assert r.accept(bytes(forged)) is Reject.FORGED
    assert isinstance(r.accept(s.encode(Kind.HEARTBEAT)[1]), Message)


@given(st.lists(st.integers(0, 300), min_size=1, max_size=200), st.integers(1, 80))
@settings(max_examples=300, deadline=None)
def test_replay_window_matches_reference(seqs, size):
    """Against a direct model: accept iff never seen and > highest − size."""
    w = ReplayWindow(size)
    seen: set[int] = set()
    highest = -1
    for s in seqs:
        expect = s not in seen and s > highest - size
        assert w.check_and_update(s) == expect
        if expect:
            seen.add(s)
            highest = max(highest, s)


def test_reordering_within_the_window_is_accepted_once():
    s = Sender(KEY, 1, start_seq=0)
    pkts = [s.encode(Kind.MASTER, np.array([float(i)]))[1] for i in range(100)]
    order = np.random.default_rng(0).permutation(100)
    r = Receiver(KEY, window=128)
    assert all(isinstance(r.accept(pkts[i]), Message) for i in order)
    assert all(r.accept(pkts[i]) is Reject.REPLAYED for i in order)
    assert r.accepted == 100 and r.rejected["replayed"] == 100


def test_senders_have_separate_windows():
    r = Receiver(KEY)
    a = Sender(KEY, 1, start_seq=5).encode(Kind.HEARTBEAT)[1]
    b = Sender(KEY, 2, start_seq=5).encode(Kind.HEARTBEAT)[1]
    assert isinstance(r.accept(a), Message) and isinstance(r.accept(b), Message)


def test_restarted_sender_is_not_a_replay():
    r = Receiver(KEY)
    for _ in range(2):  # two incarnations of the same node id, default start_seq
        s = Sender(KEY, 4)
        assert all(isinstance(r.accept(s.encode(Kind.HEARTBEAT)[1]), Message) for _ in range(5))


def test_key_handling(tmp_path, monkeypatch):
    k = generate_key()
    assert len(k.raw) == 32 and k.hex() not in repr(k) and k.hex() not in str(k)
    p = write_key(tmp_path / "key", k)
    assert (os.stat(p).st_mode & 0o777) == 0o600
    assert load_key(p).raw == k.raw
    monkeypatch.setenv("SMMS_KEY", k.hex())
    assert load_key().raw == k.raw
    monkeypatch.setenv("SMMS_KEY", "zz")
    with pytest.raises(ValueError, match=r"\$SMMS_KEY: not a hex") as exc:
        load_key()
    assert "zz" not in str(exc.value)
    monkeypatch.setenv("SMMS_KEY", "ab" * 4)
    with pytest.raises(ValueError, match="too short"):
        load_key()
    monkeypatch.delenv("SMMS_KEY")
    with pytest.raises(ValueError, match="SMMS_KEY"):
        load_key()
    with pytest.raises(ValueError, match="key file .*missing"):
        load_key(tmp_path / "missing")


def test_encode_validates_fields():
    with pytest.raises(ValueError, match="sender"):
        encode(Message(Kind.HEARTBEAT, 2**32, 0, 0.0), KEY)
    with pytest.raises(ValueError, match="1-D"):
        encode(Message(Kind.MASTER, 0, 0, 0.0, np.zeros((2, 2))), KEY)
    with pytest.raises(ValueError, match=r"SLAVE fields \(step, slave, flags\): out of range"):
        encode(Message(Kind.SLAVE, 0, 0, 0.0, np.zeros(2), slave=2**40), KEY)


@given(messages())
@settings(max_examples=100, deadline=None)
def test_peek_reads_the_header_without_the_key(msg):
    h = peek(encode(msg, KEY))
    assert (h.kind, h.n, h.sender, h.seq, h.t_send) == (int(msg.kind), msg.x.size, msg.sender,
                                                        msg.seq, msg.t_send)


@given(st.binary(max_size=64))
@settings(max_examples=200, deadline=None)
def test_peek_never_raises(blob):
    h = peek(blob)
    assert h is None or blob[:4] == b"SMMS"


def test_the_route_is_signed_and_each_key_takes_only_its_senders():
    """A packet is authentic only on the key it was signed for, and a key takes only its
    kinds/senders/hops (transport.expect_for); the netem's re-signed forward is accepted on
    net/m/x, the master's original copy re-published there is ``misrouted``."""
    from smms.live.messages import SENDER_NETEM
    from smms.live.transport import Keys, expect_for

    k = Keys("route")
    master = Sender(KEY, 0, start_seq=1)
    netem = Sender(KEY, SENDER_NETEM, start_seq=1)
    msg, pkt = master.encode(Kind.MASTER, np.array([1.0, 2.0]), t_send=0.0, channel=k.master_x)
    r = Receiver(KEY)
    assert isinstance(r.accept(pkt, expect_for(k.master_x)), Message)
    assert r.accept(pkt, expect_for(k.master_x_net)) is Reject.MISROUTED   # re-routed
    assert r.accept(pkt, expect_for(k.slave_x(1))) is Reject.MISROUTED     # cross-posted
    fwd = netem.forward(msg, k.master_x_net)
    got = r.accept(fwd, expect_for(k.master_x_net))
    assert isinstance(got, Message) and (got.sender, got.hop) == (SENDER_NETEM, 1)
    np.testing.assert_array_equal(got.x, msg.x)
    # the right channel but the wrong kind or sender (a key holder's bug) is misrouted too
    _, wrong = master.encode(Kind.PICK, np.array([0.0, 0.0]), channel=k.gw_pick)
    assert r.accept(wrong, expect_for(k.gw_pick)) is Reject.MISROUTED
    s3 = Sender(KEY, 3, start_seq=1)
    _, other_slave = s3.encode(Kind.SLAVE, np.zeros(2), slave=2, channel=k.slave_x(1))
    assert r.accept(other_slave, expect_for(k.slave_x(1))) is Reject.MISROUTED
    _, own = s3.encode(Kind.SLAVE, np.zeros(2), slave=2, channel=k.slave_x(3))
    assert isinstance(r.accept(own, expect_for(k.slave_x(3))), Message)
    assert r.stats()["misrouted"] == 4
    # a misrouted packet never moves a replay window: the same seq still passes on its key
    assert r.windows[0].highest == msg.seq
