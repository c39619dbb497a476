"""The blocked per-agent layout of :mod:`smms.lanes` and the engine's invariance to it.

The lane kernels compute every agent with the same IEEE operations whatever the number of
lanes per block and however the blocks are shared among threads, so runs must agree bit for
bit across those choices (padding lanes included: they must not leak into real agents).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smms import engine as E
from smms import lanes as La
from smms.scenario import load_scenario
from smms.simulate import build_state, run_state, thread_chunks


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
    assert full.shape == (La.NR, A)
    for r, v in cols.items():
        np.testing.assert_array_equal(full[r], v)
    lg = L.bit_length() - 1
    for k in range(nb * L):
        for r in (La.R_S, La.R_TH + 2, La.R_CUR + La.C_ABS, La.NR - 1):
            # real agents at their index; padding lanes are copies of agent 0 (the master)
            assert ag[La.index(lg, k, r)] == cols[r][k if k < A else 0]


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
@pytest.mark.parametrize("N", [3, 9])
def test_results_do_not_depend_on_lanes_or_thread_sharing(scheme, N):
    sc = _scenario(scheme, N)
    ref = _run(sc, La.LANES_SMALL, 1)
    assert np.all(np.isfinite(ref.S))
    for lanes, chunks in [(La.LANES, 1), (La.LANES, 2), (La.LANES, 3), (La.LANES_SMALL, 2)]:
        if lanes == La.LANES_SMALL and chunks > 1:
            continue  # thread sharing is an 8-lane path only
        other = _run(sc, lanes, chunks)
        np.testing.assert_array_equal(other.S, ref.S)
        np.testing.assert_array_equal(other.tau, ref.tau)
        for name in ("log_q", "log_tau", "log_sync_stats", "st_ctrl", "st_b", "picks", "ev_t",
                     "ev_agent"):
            np.testing.assert_array_equal(getattr(other, name), getattr(ref, name))
    if scheme == "etc":  # the control trigger acted at different times for different agents
        counts = ref.st_ctrl[:, E.ST_COUNT]
        assert 1 < counts.min() < sc.n_steps and len(set(counts)) > 1


def test_build_state_rejects_bad_lanes_and_chunks():
    sc = load_scenario("paper-etc", {"duration": 0.01})
    with pytest.raises(ValueError, match="lanes"):
        build_state(sc, lanes=6)
    with pytest.raises(ValueError, match="chunks"):
        build_state(sc, chunks=-1)
    with pytest.raises(ValueError, match="chunks"):
        build_state(sc, lanes=4, chunks=2)


def test_thread_chunks_only_for_many_agents():
    assert thread_chunks(4) == 1
    assert thread_chunks(10_000) in (1, __import__("numba").get_num_threads())


def test_lane_kernel_is_vectorized():
    """The engine's speed rests on LLVM turning the lane loop into SIMD code. Guard against a
    change that silently falls back to scalar code (an index Numba cannot prove non-negative,
    a refcount or exception branch inside the loop): compile the kernel afresh and look for
    vector arithmetic in its LLVM IR (the cached kernel carries no IR)."""
    import re

    from numba import njit

    if "_nrt" not in La._KERNEL:
        pytest.skip("this Numba has no '_nrt' option: the kernels run refcounted (scalar)")
    opts = {k: v for k, v in La._KERNEL.items() if k != "cache"}
    kern = njit(**opts)(La.step_lanes4.py_func)
    sc = load_scenario("paper-etc", {"duration": 0.01})
    st_ = build_state(sc)
    e = tuple(float(v) for v in st_.stage[0])
    kern(st_.ag, int(st_.icfg[E.I_NBLOCKS]), e, e, e, (0.0,) * 4, (0.1, 0.2, 0.3, 0.4),
         sc.dt, 9.81, False)
    ir = "".join(kern.inspect_llvm().values())
    widths = [int(w) for w in re.findall(r"fmul <(\d+) x double>", ir)]
    assert len(widths) > 100 and min(widths) >= 2, (
        f"lane kernel not vectorized: {len(widths)} vector multiplies")
