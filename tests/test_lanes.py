"""The blocked per-agent layout of :mod:`smms.sim.lanes` and the engine's invariance to it.

The lane kernels compute every agent with the same IEEE operations whatever the number of
lanes per block and however the blocks are shared among threads, so runs must agree bit for
bit across those choices (padding lanes included: they must not leak into real agents).
"""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smms.laws.control import CTL_HELD
from smms.scenario import load_scenario
from smms.sim import engine as E
from smms.sim import lanes as La
from smms.sim.build import PAR_MIN_AGENTS, build_state, thread_chunks
from smms.simulate import run_state


@settings(max_examples=60, deadline=None)
@given(A=st.integers(1, 40), L=st.sampled_from([La.LANES_SMALL, La.LANES]),
       seed=st.integers(0, 2**31 - 1))
def test_pack_unpack_and_index_agree(A, L, seed):
    rng = np.random.default_rng(seed)
    cols = {r: rng.standard_normal(A) for r in range(La.NR)}
    ag = La.pack(cols, A, L)
    nb = La.n_blocks(A, L)
    assert ag.shape == (nb * La.NR * L,) and nb * L >= A > (nb - 1) * L
    full = La.unpack(ag, A, L, slice(None))
    assert full.shape == (La.NR, A) and La.unpack(ag, A, L, 3).shape == (A,)
    for r, v in cols.items():
        np.testing.assert_array_equal(full[r], v)
    lg = L.bit_length() - 1
    padded = La.unpack(ag, A, L, slice(None), padding=True)
    assert padded.shape == (La.NR, nb * L)
    for k in range(nb * L):
        for r in range(La.NR):
            assert ag[La.index(lg, k, r)] == padded[r, k]
    np.testing.assert_array_equal(padded[:, :A], full)
    if nb * L > A:  # padding: an inert arm with the master's parameters, at rest
        pad = padded[:, A:]
        th = slice(La.R_TH, La.R_TH + La.NP)
        np.testing.assert_array_equal(pad[th], np.repeat(full[th, :1], pad.shape[1], axis=1))
        assert np.all(pad[La.R_S] == -0.5 * np.pi) and np.all(pad[La.R_S + 1:La.R_S + 4] == 0)
        assert np.all(pad[La.R_GAIN + La.G_GAMMA] == 0) and np.all(pad[La.R_MASTER] == 0)


def test_lanes_for_avoids_padding_for_the_default_team():
    assert La.lanes_for(4) == 4 and La.lanes_for(1) == 4
    assert La.lanes_for(5) == 8 and La.lanes_for(10_001) == 8


def _scenario(scheme: str, N: int):
    """N slaves with every force on (operator, wall, disturbance) and unequal parameters."""
    base = load_scenario("e2-teleop")
    slaves = base.data["plant"]["slaves"]
    return load_scenario("e2-teleop", {
        "scheme": scheme, "duration": 0.8, "formation": {"radius": 0.2},
        "operator.t_on": 0.1, "operator.t_off": 0.7, "disturbance.agents": "all",
        "plant.slaves": [copy.deepcopy(slaves[i % len(slaves)]) for i in range(N)]})


def _run(sc, lanes: int, chunks: int):
    st_ = build_state(sc, lanes=lanes, chunks=chunks)
    assert st_.lanes == lanes and int(st_.icfg[E.I_CHUNKS]) == chunks
    run_state(st_, sc.n_steps)
    assert int(st_.ist[E.S_STATUS]) == E.STATUS_OK
    return st_


@pytest.mark.parametrize("scheme", ["etc", "etcom", "periodic"])
@pytest.mark.parametrize("N", [3, 9, 20])
def test_results_do_not_depend_on_lanes_or_thread_sharing(scheme, N):
    """N = 3: one block of 4 or 8; N = 9: 3 blocks of 4 or 2 of 8; N = 20: 3 blocks of 8,
    shared unevenly among 2 chunks (with more than one Numba thread, on different threads)."""
    sc = _scenario(scheme, N)
    ref = _run(sc, La.LANES_SMALL, 1)
    assert np.all(np.isfinite(ref.S))
    for chunks in (1, 2, 3):
        other = _run(sc, La.LANES, chunks)
        np.testing.assert_array_equal(other.S, ref.S)
        np.testing.assert_array_equal(other.tau, ref.tau)
        for name in ("log_q", "log_tau", "log_sync_stats", "st_ctrl", "st_b", "picks", "ev_t",
                     "ev_agent"):
            np.testing.assert_array_equal(getattr(other, name), getattr(ref, name))
    if scheme == "etc":  # the control trigger acted at different times for different agents
        counts = ref.st_ctrl[:, E.ST_COUNT]
        assert 1 < counts.min() < sc.n_steps and len(set(counts)) > 1


@pytest.mark.parametrize("preset", ["paper-etc", "e2-teleop"])
def test_padding_lanes_stay_at_rest(preset):
    """Padding lanes are computed with their block for the whole run: they must stay bounded
    (here: at rest) whatever the real agents do under gravity, operator and disturbance."""
    sc = load_scenario(preset, {"duration": 20.0, "disturbance.agents": "all"})
    st_ = build_state(sc, lanes=La.LANES)
    A = st_.n_agents
    before = La.unpack(st_.ag, A, La.LANES, slice(None), padding=True)[:, A:]
    run_state(st_, sc.n_steps)
    assert int(st_.ist[E.S_STATUS]) == E.STATUS_OK
    after = La.unpack(st_.ag, A, La.LANES, slice(None), padding=True)[:, A:]
    assert after.shape[1] == La.LANES - A > 0
    plant = slice(La.R_S, La.R_S + 4)  # q, q̇: the unactuated arm hangs at rest
    np.testing.assert_allclose(after[plant], before[plant], rtol=0, atol=1e-9)
    # x, ẋ: a stable linear filter of the received master value, so as bounded as that value
    x = after[La.R_S + 4:La.R_S + 8]
    assert np.all(np.isfinite(x)) and np.max(np.abs(x)) < 5.0
    est = slice(La.R_S + La.NS - La.NP, La.R_S + La.NS)
    np.testing.assert_array_equal(after[est], before[est])  # θ̂: no adaptation


def test_build_state_lanes_and_chunks_arguments():
    sc = load_scenario("paper-etc", {"duration": 0.01})
    assert build_state(sc).lanes == La.LANES_SMALL  # N = 3: no padding
    assert build_state(sc, lanes=np.int64(8)).lanes == La.LANES
    assert build_state(sc, chunks=2).lanes == La.LANES  # thread sharing picks 8 lanes
    for bad in (6, 8.0, True, "8"):
        with pytest.raises(ValueError, match="lanes"):
            build_state(sc, lanes=bad)
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="chunks"):
            build_state(sc, chunks=bad)
    with pytest.raises(ValueError, match="chunks"):
        build_state(sc, lanes=4, chunks=2)


def test_thread_chunks_threshold():
    import numba

    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        assert thread_chunks(10_000) == 1
        if numba.config.NUMBA_NUM_THREADS >= 2:
            numba.set_num_threads(2)
            assert thread_chunks(PAR_MIN_AGENTS - 1) == 1
            assert thread_chunks(PAR_MIN_AGENTS) == 2
    finally:
        numba.set_num_threads(old)


#: x86 floating-point arithmetic on doubles: packed (``…pd``, SIMD) and scalar (``…sd``)
_X86_ARITH = r"v?(?:add|sub|mul|div|fn?m(?:add|sub)\d*)"


def _cached_machine_code(disp) -> list[str]:
    """The disassembly (``objdump -d``) of every compiled version of ``disp`` in Numba's
    cache file: the machine code this process loaded and runs. Empty when there is no
    cache file or no ``objdump``."""
    import shutil
    import struct
    import subprocess
    import tempfile
    from pathlib import Path

    cache_file = getattr(getattr(disp, "_cache", None), "_cache_file", None)
    if cache_file is None or shutil.which("objdump") is None:
        return []
    out = []
    for data_name in cache_file._load_index().values():  # the current source's entries
        raw = (Path(cache_file._cache_path) / data_name).read_bytes()
        at = raw.find(b"\x7fELF")  # the pickled object file (ELF64)
        if at < 0:
            continue
        (shoff,) = struct.unpack_from("<Q", raw, at + 0x28)
        shentsize, shnum = struct.unpack_from("<HH", raw, at + 0x3A)
        with tempfile.NamedTemporaryFile(suffix=".o") as obj:
            obj.write(raw[at:at + shoff + shentsize * shnum])
            obj.flush()
            out.append(subprocess.run(["objdump", "-d", "--no-show-raw-insn", obj.name],
                                      capture_output=True, text=True, check=True).stdout)
    return out


@pytest.mark.parametrize("lanes", [La.LANES_SMALL, La.LANES])
def test_lane_kernel_is_vectorized(lanes):
    """The engine's speed rests on LLVM turning the lane loop into SIMD code. Guard against a
    change that silently falls back to scalar code (an index Numba cannot prove non-negative,
    a refcount or exception branch inside the loop): look for packed double arithmetic in the
    kernel's machine code, read from Numba's cache file (the code that runs; x86 with
    objdump), else compile the kernel afresh and look in its LLVM IR."""
    from numba import njit

    if "_nrt" not in La._KERNEL:
        pytest.skip("this Numba has no '_nrt' option: the kernels run refcounted (scalar)")
    disp = La.step_lanes4 if lanes == La.LANES_SMALL else La.step_lanes8
    sc = load_scenario("paper-etc", {"duration": 0.01})
    st_ = build_state(sc, lanes=lanes)
    e = tuple(float(v) for v in st_.stage[0])
    args = (st_.ag, int(st_.icfg[E.I_NBLOCKS]), e, e, e, (0.0,) * 4, (0.1, 0.2, 0.3, 0.4),
            sc.dt, 9.81, False, False, CTL_HELD)  # the types of run_chunk's call
    disp(*args)  # loaded from the cache (warmed by the session), or compiled into it
    codes = _cached_machine_code(disp)
    for asm in codes:
        ops = re.findall(r"^\s+[0-9a-f]+:\s+(\S+)", asm, re.M)
        packed = sum(bool(re.fullmatch(_X86_ARITH + "pd", o)) for o in ops)
        scalar = sum(bool(re.fullmatch(_X86_ARITH + "sd", o)) for o in ops)
        assert packed > 100 and scalar * 10 < packed, (
            f"lane kernel not vectorized: {packed} packed, {scalar} scalar double operations")
    if codes:
        return
    opts = {k: v for k, v in La._KERNEL.items() if k != "cache"}
    kern = njit(**opts)(disp.py_func)
    kern(*args)
    ir = "".join(kern.inspect_llvm().values())
    widths = [int(w) for w in re.findall(r"fmul <(\d+) x double>", ir)]
    assert len(widths) > 100 and min(widths) >= 2, (
        f"lane kernel not vectorized: {len(widths)} vector multiplies")
