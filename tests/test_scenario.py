"""Scenario validation: one test per class of bad input (DESIGN §3), overrides, presets."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

from smms.scenario import (
    ScenarioError,
    apply_overrides,
    from_dict,
    load_scenario,
    parse_override,
    preset_names,
)

REF = Path(__file__).parent / "reference"


@pytest.fixture()
def raw() -> dict:
    return tomllib.loads((REF / "golden-etc.toml").read_text())


def _err(raw: dict, key: str, value, expect_key: str | None = None, match: str | None = None):
    bad = apply_overrides(raw, {key: value})
    with pytest.raises(ScenarioError) as info:
        from_dict(bad)
    assert info.value.key == (expect_key or key), str(info.value)
    if match:
        assert match in info.value.reason, info.value.reason
    return info.value


def test_golden_scenario_is_valid(raw):
    sc = from_dict(raw)
    assert sc.N == 2 and sc.n == 2 and sc.p == 5
    assert sc.n_steps == 10_000 and sc.h_steps == 20 and sc.log_every == 10
    assert sc.forward.bound == pytest.approx(0.0503) and sc.backward.rate == 0.0
    np.testing.assert_allclose(sc.offsets[1:].sum(axis=0), 0.0)


def test_unknown_top_level_key(raw):
    raw["durations"] = 3.0
    with pytest.raises(ScenarioError, match="unknown key") as info:
        from_dict(raw)
    assert info.value.key == "durations"


def test_unknown_nested_key(raw):
    _err(raw, "network.forward.bund", 0.1, match="unknown key")
    _err(raw, "gains.kapa", 1.0, match="unknown key")


def test_wrong_shape(raw):
    _err(raw, "plant.master.q0", [0.1, 0.2, 0.3], match="must have 2 values")
    _err(raw, "formation.offsets", [[0.3, 0.0]], match="N = 2")
    _err(raw, "gains.alpha_s", [1.0, 2.0, 3.0], match="must have 2 values")


def test_rate_at_least_one(raw):
    _err(raw, "network.backward", {"kind": "random", "bound": 0.1, "rate": 1.0},
         expect_key="network.backward.rate", match="< 1")
    _err(raw, "network.forward", {"kind": "sine", "bound": 0.5, "period": 1.0},
         expect_key="network.forward.period", match="< 1")


def test_non_positive_gains(raw):
    _err(raw, "gains.kappa", 0.0, match="> 0")
    _err(raw, "gains.beta_m", -1.0, match="> 0")
    _err(raw, "trigger.sigma", 0.0, match="> 0")


def test_offsets_must_sum_to_zero(raw):
    _err(raw, "formation.offsets", [[0.3, 0.0], [-0.2, 0.0]], match="sum to zero")


def test_h_not_multiple_of_dt(raw):
    _err(raw, "network.h", 0.0125, match="multiple of dt")
    _err(raw, "log_dt", 0.0015, match="multiple of dt")


def test_non_finite(raw):
    _err(raw, "duration", float("nan"), match="finite")
    _err(raw, "gains.lam", float("inf"), match="finite")


def test_wrong_types_and_choices(raw):
    _err(raw, "scheme", "fast", match="one of")
    _err(raw, "network.protocol", "fifo", match="one of")
    _err(raw, "network.heartbeat", "yes", match="true or false")
    _err(raw, "duration", "10", match="number")


def test_delay_value_above_bound(raw):
    _err(raw, "network.forward.value", 0.2, match="≤ bound")


def test_missing_required(raw):
    bad = copy.deepcopy(raw)
    del bad["plant"]["master"]["m1"]
    with pytest.raises(ScenarioError) as info:
        from_dict(bad)
    assert info.value.key == "plant.master.m1"


def test_trace_checked_against_bound_and_rate(tmp_path, raw):
    f = tmp_path / "trace.csv"
    f.write_text("time,delay\n0,0.01\n1,0.02\n2,0.5\n")
    _err(raw, "network.backward", {"kind": "trace", "file": str(f), "bound": 0.1},
         expect_key="network.backward.bound", match="reaches")
    f.write_text("0,0.01\n0.01,0.03\n")  # slope 2
    _err(raw, "network.backward", {"kind": "trace", "file": str(f)},
         expect_key="network.backward.rate", match="< 1")
    f.write_text("0,0.01\n1,0.02\n2,0.015\n")
    sc = from_dict(apply_overrides(raw, {"network.backward": {"kind": "trace", "file": str(f)}}))
    assert sc.backward.bound == pytest.approx(0.02)
    assert sc.backward.rate == pytest.approx(0.01)


def test_wall_and_operator_validation(raw):
    _err(raw, "environment.walls", [{"slave": 5, "joint": 1, "position": 0.2}],
         expect_key="environment.walls[0].slave", match="1..N")
    _err(raw, "operator", {"kind": "spring", "t_on": 2.0, "t_off": 1.0},
         expect_key="operator.t_off", match="> t_on")


def test_overrides_parse_and_apply(raw):
    assert parse_override("network.h=0.01") == ("network.h", 0.01)
    assert parse_override("network.protocol=rr") == ("network.protocol", "rr")
    assert parse_override("network.heartbeat=false") == ("network.heartbeat", False)
    sc = from_dict(apply_overrides(raw, ["network.h=0.04", "plant.slaves.1.m1=2.0"]))
    assert sc.h == 0.04 and sc.theta[2, 3] == pytest.approx(2.0 * 0.15 + 1.1 * 0.3)
    with pytest.raises(ScenarioError):
        parse_override("novalue")


def test_both_slave_forms_rejected(raw):
    _err(raw, "plant.slave", {"count": 2}, expect_key="plant.slaves", match="not both")


def test_identical_slaves_table():
    base = load_scenario("paper-etc")
    raw = copy.deepcopy(base.data)
    slave = dict(raw["plant"]["slaves"][0])
    del raw["plant"]["slaves"]
    raw["plant"]["slave"] = {**slave, "count": 50, "q0_spread": 0.1}
    raw["formation"] = {"radius": 0.2}
    sc = from_dict(raw)
    assert sc.N == 50
    assert np.all(np.abs(sc.q0[1:] - np.array(slave["q0"])) <= 0.1 + 1e-12)
    assert len(np.unique(sc.q0[1:, 0])) == 50
    np.testing.assert_allclose(sc.offsets[1:].sum(axis=0), 0.0, atol=1e-12)
    sc2 = sc.with_overrides(["plant.slave.count=7"])
    assert sc2.N == 7


def test_presets_load_and_roundtrip(tmp_path):
    names = preset_names()
    assert {"paper-etc", "paper-etcom", "paper-periodic", "paper-etc-rr"} <= set(names)
    for name in names:
        sc = load_scenario(name)
        path = sc.save(tmp_path / f"{name}.toml")
        again = load_scenario(path)
        assert again.data == sc.data
        np.testing.assert_array_equal(again.theta, sc.theta)


def test_unknown_preset_names_the_presets():
    with pytest.raises(ScenarioError, match="paper-etc"):
        load_scenario("no-such-preset")


def test_delay_keys_a_kind_does_not_use_are_errors(raw):
    """A key the kind ignores (e.g. a rate on a constant delay) is an error, never dropped."""
    _err(raw, "network.forward", {"kind": "constant", "value": 0.05, "rate": 0.5},
         expect_key="network.forward.rate", match="not used by kind = 'constant'")
    _err(raw, "network.forward", {"kind": "sine", "bound": 0.05, "value": 0.01},
         expect_key="network.forward.value", match="not used")
    _err(raw, "network.backward", {"kind": "random", "bound": 0.05, "rate": 0.1, "file": "x"},
         expect_key="network.backward.file", match="not used")


def test_bad_types_name_the_key(raw):
    _err(raw, "network.forward", {"kind": "trace", "file": 3},
         expect_key="network.forward.file", match="path string")
    _err(raw, "plant.model", "scara", match="one of")
    _err(raw, "plant.model", ["x"], match="one of")
    _err(raw, "limits.divergence", 1e300, match="≤ 1e6")


def test_seed_streams_are_independent(raw):
    """Initial-state spread and the two delay walks use separate random streams."""
    base = copy.deepcopy(raw)
    slave = base["plant"].pop("slaves")[0]
    base["plant"]["slave"] = {**slave, "count": 4, "q0_spread": 0.1}
    base["network"]["Q"] = 1.0
    base["formation"] = {"radius": 0.1}
    rnd = {"kind": "random", "bound": 0.1, "rate": 0.5}
    base["network"]["forward"] = dict(rnd)
    base["network"]["backward"] = dict(rnd)
    sc = from_dict(base)
    assert not np.array_equal(sc.forward.knots_v, sc.backward.knots_v)
    other = from_dict({**base, "seed": 1})
    assert not np.array_equal(sc.q0, other.q0)


def test_long_runs_keep_the_log_bounded(raw):
    """At most log.max_rows rows: a long run logs less often and says so."""
    sc = from_dict(apply_overrides(raw, {"duration": 3600.0, "log.max_rows": 1000}))
    assert sc.n_steps // sc.log_every + 1 <= 1000
    assert sc.log_every * sc.dt > sc.data["log_dt"]
    short = from_dict(raw)
    assert short.log_every * short.dt == pytest.approx(short.data["log_dt"])
