"""The JSON Schema of scenario files (``smms.scenario.schema``) against the validator
(``smms.scenario``).

The ``jsonschema`` package is not installed in the project's environment, so the schema is
checked with the small draft 2020-12 validator below, which implements exactly the keywords the
schema uses and refuses any other keyword (so it cannot silently ignore a rule); when
``jsonschema`` is importable it validates every instance as well.
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from pathlib import Path

import pytest

from smms import scenario as S
from smms.laws.network import DELAY_KINDS
from smms.scenario.schema import scenario_schema, schema_keys

PRESETS = sorted((Path(S.__file__).parents[1] / "presets").glob("*.toml"))
REFERENCE = sorted((Path(__file__).parent / "reference").glob("*.toml"))
_ANNOTATIONS = {"description", "default", "title", "$schema", "$id"}
_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
}


def _errors(v, s: dict, path: str = "$") -> list[str]:
    """Errors of instance ``v`` against schema ``s`` (the subset of draft 2020-12 in use)."""
    errs: list[str] = []
    for kw, arg in s.items():
        if kw in _ANNOTATIONS or kw in ("then", "else"):
            continue
        if kw == "type":
            if not _TYPES[arg](v):
                errs.append(f"{path}: not of type {arg}")
        elif kw == "enum":
            if v not in arg or isinstance(v, bool) != any(isinstance(a, bool) for a in arg
                                                             if a == v):
                errs.append(f"{path}: {v!r} not one of {arg}")
        elif kw == "const":
            if v != arg or type(v) is not type(arg):
                errs.append(f"{path}: {v!r} is not {arg!r}")
        elif kw in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
            if _TYPES["number"](v):
                ok = {"minimum": v >= arg, "maximum": v <= arg, "exclusiveMinimum": v > arg,
                      "exclusiveMaximum": v < arg}[kw]
                if not ok:
                    errs.append(f"{path}: {v} violates {kw} {arg}")
        elif kw in ("minItems", "maxItems"):
            if isinstance(v, list) and not (len(v) >= arg if kw == "minItems" else len(v) <= arg):
                errs.append(f"{path}: {len(v)} items violates {kw} {arg}")
        elif kw == "items":
            if isinstance(v, list):
                for i, x in enumerate(v):
                    errs += _errors(x, arg, f"{path}[{i}]")
        elif kw == "properties":
            if isinstance(v, dict):
                for k, sub in arg.items():
                    if k in v:
                        errs += _errors(v[k], sub, f"{path}.{k}")
        elif kw == "additionalProperties":
            if isinstance(v, dict):
                extra = [k for k in v if k not in s.get("properties", {})]
                for k in extra:
                    if arg is False:
                        errs.append(f"{path}: unknown key {k!r}")
                    elif isinstance(arg, dict):
                        errs += _errors(v[k], arg, f"{path}.{k}")
        elif kw == "required":
            if isinstance(v, dict):
                errs += [f"{path}: missing {k!r}" for k in arg if k not in v]
        elif kw == "propertyNames":
            if isinstance(v, dict):
                for k in v:
                    errs += _errors(k, arg, f"{path} key {k!r}")
        elif kw == "allOf":
            for sub in arg:
                errs += _errors(v, sub, path)
        elif kw == "anyOf":
            if all(_errors(v, sub, path) for sub in arg):
                errs.append(f"{path}: matches none of anyOf")
        elif kw == "oneOf":
            if sum(not _errors(v, sub, path) for sub in arg) != 1:
                errs.append(f"{path}: does not match exactly one of oneOf")
        elif kw == "not":
            if not _errors(v, arg, path):
                errs.append(f"{path}: matches a 'not' schema")
        elif kw == "if":
            branch = "then" if not _errors(v, arg, path) else "else"
            if branch in s:
                errs += _errors(v, s[branch], path)
        else:
            raise AssertionError(f"schema keyword {kw!r} at {path} is not implemented here")
    return errs


def _validate(instance, schema) -> list[str]:
    errs = _errors(instance, schema)
    try:
        import jsonschema
    except ImportError:
        return errs
    other = sorted(e.message for e in jsonschema.Draft202012Validator(schema).iter_errors(
        instance))
    assert bool(other) == bool(errs), (other, errs)
    return errs


@pytest.fixture(scope="module")
def schema():
    return scenario_schema()


def _raw(path: Path) -> dict:
    return tomllib.loads(path.read_text())


def _base() -> dict:
    return _raw(Path(S.__file__).parents[1] / "presets" / "paper-etc.toml")


# ---------------------------------------------------------------- the schema itself


def test_schema_is_draft_2020_12_json(schema):
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert json.loads(json.dumps(schema)) == schema
    assert schema["properties"]["scheme"]["enum"] == list(S.SCHEMES)
    assert schema["properties"]["network"]["properties"]["forward"]["properties"]["kind"][
        "enum"] == list(DELAY_KINDS)


def test_every_key_has_a_description(schema):
    """A key added to the validator but not described in smms.scenario.schema._INFO fails here."""
    def walk(s, path):
        for k, sub in s.get("properties", {}).items():
            assert sub.get("description"), \
                f"{path}.{k}: no description in smms.scenario.schema._INFO"
            walk(sub, f"{path}.{k}")
        if isinstance(s.get("items"), dict):
            walk(s["items"], path + "[]")

    walk(schema, "")


# ---------------------------------------------------------------- shipped files validate


@pytest.mark.parametrize("path", PRESETS + REFERENCE, ids=lambda p: p.name)
def test_shipped_scenarios_validate(schema, path):
    raw = _raw(path)
    assert _validate(raw, schema) == []
    # the resolved scenario (every default written out, as `Scenario.save` writes it) too
    resolved = json.loads(json.dumps(S._toml_safe(S.from_dict(raw, base_dir=path.parent).data)))
    assert _validate(resolved, schema) == []


def test_presets_found():
    assert len(PRESETS) >= 8 and any(p.stem == "paper-etc" for p in PRESETS)


# ---------------------------------------------------------------- bad files fail


def _set(raw: dict, dotted: str, value) -> dict:
    raw = copy.deepcopy(raw)
    *head, last = dotted.split(".")
    t = raw
    for k in head:
        t = t[int(k)] if isinstance(t, list) else t.setdefault(k, {})
    t[last] = value
    return raw


@pytest.mark.parametrize("dotted,value", [
    ("bogus", 1.0),                                    # unknown top-level key
    ("gains.kapa", 5.0),                               # misspelt key
    ("network.forward.perod", 2.0),                    # misspelt delay key
    ("plant.master.m3", 1.0),                          # not a planar2 parameter
    ("plant.master.payload_mass", 1.0),                # payload on a planar2 arm
    ("network.forward", {"kind": "constant", "value": 0.01, "period": 1.0}),  # other kind's key
    ("network.h", "fast"),                             # wrong type
    ("scheme", "eventual"),                            # not a scheme
    ("network.protocol", "fifo"),                      # not a protocol
    ("network.backward", {"kind": "sine", "bound": 0.05, "rate": 1.5}),  # rate >= 1
    ("gains.alpha_m", -1.0),                           # not positive
    ("environment.walls", [{"slave": 1, "joint": 1, "position": 0.1, "colour": "red"}]),
    ("environment.walls", [{"slave": 1, "joint": 1}]),  # position missing
    ("formation.offsets", [[0.1, 0.0], [-0.1, 0.0], [0.0, 0.0]]),  # offsets and radius
])
def test_bad_scenarios_fail_schema_and_validator(schema, dotted, value):
    raw = _set(_base(), dotted, value)
    assert _validate(raw, schema), f"schema accepted {dotted} = {value!r}"
    with pytest.raises(S.ScenarioError):
        S.from_dict(raw)


def test_plant_needs_exactly_one_slave_form(schema):
    raw = _base()
    both = _set(raw, "plant.slave", {"count": 2, **raw["plant"]["slaves"][0]})
    neither = copy.deepcopy(raw)
    del neither["plant"]["slaves"]
    for bad in (both, neither):
        assert _validate(bad, schema)
        with pytest.raises(S.ScenarioError, match="plant.slaves"):
            S.from_dict(bad)


# ---------------------------------------------------------------- schema keys == validator keys


def _coverage_scenarios() -> list[dict]:
    """Scenarios that make the validator check every table it has (and every arm form)."""
    out = [_raw(p) for p in PRESETS]
    base = _base()
    out.append(_set(base, "environment.walls", [{"slave": 1, "joint": 2, "position": 0.3}]))
    for kind, table in (("none", {}), ("constant", {"value": 0.01}),
                        ("sine", {"bound": 0.05, "period": 2.0}),
                        ("random", {"bound": 0.05, "rate": 0.2})):
        out.append(_set(base, "network.forward", {"kind": kind, **table}))
    out.append(_set(base, "network.faults", {"loss": 0.1, "reorder": 0.05}))
    chain = copy.deepcopy(base)
    chain["plant"] = {"model": "ur5", "gravity": 9.81, "master": {"q0": [0.0] * 6},
                      "slave": {"count": 3, "q0": [0.1] * 6}}
    out.append(chain)
    # the plant's unmodelled physics: plant level and per arm, in both arm forms
    fric, sens = {"viscous": 0.1, "coulomb": 0.1, "smoothing": 0.05}, {"noise": 1e-5}
    phys = copy.deepcopy(chain)
    phys["plant"].update(friction=fric, sensor=sens, joint_stops={"stiffness": 500.0})
    phys["plant"]["master"].update(friction=fric, sensor=sens)
    phys["plant"]["slave"].update(friction=fric, sensor=sens)
    out.append(phys)
    listed = copy.deepcopy(phys)
    del listed["plant"]["slave"]
    listed["plant"]["slaves"] = [{"q0": [0.1] * 6, "friction": fric, "sensor": sens},
                                 {"q0": [0.2] * 6}]
    out.append(listed)
    return out


def _norm(key: str) -> str:
    """Validator table key -> schema path: ``plant.slaves[2]`` -> ``plant.slaves[]``."""
    import re

    return re.sub(r"\[\d+\]", "[]", key)


def test_schema_key_sets_equal_the_validators(schema, monkeypatch):
    """Record every (table, allowed keys) the validator checks while validating scenarios that
    reach every table; the schema must have exactly those keys at exactly those tables."""
    seen: dict[str, set[str]] = {}
    real = S._check_keys

    def record(key, table, allowed):
        seen.setdefault(_norm(key), set()).update(allowed)
        return real(key, table, allowed)

    from smms.scenario import plant, sections

    for module in (S, sections, plant):  # from_dict and the section parsers
        monkeypatch.setattr(module, "_check_keys", record)
    for raw in _coverage_scenarios():
        S.from_dict(raw, base_dir=PRESETS[0].parent)
    keys = schema_keys(schema)
    # arm tables: the schema holds the union over models (planar2 + a serial chain recorded)
    for path in set(seen) | set(keys):
        assert keys.get(path) == seen.get(path), (path, keys.get(path), seen.get(path))


def _schema_kind_keys(schema) -> dict[str, set[str]]:
    fwd = schema["properties"]["network"]["properties"]["forward"]
    return {r["if"]["properties"]["kind"]["const"]: set(r["then"]["propertyNames"]["enum"])
            for r in fwd["allOf"]}


def _validator_kind_keys() -> dict[str, set[str]]:
    """Which delay keys the validator accepts for each kind, found by trying each one."""
    values = {"kind": None, "bound": 0.05, "rate": 0.1, "value": 0.01, "period": 2.0,
              "phase": 0.0, "interval": 0.5, "start": 0.0, "file": "no-such.csv"}
    out: dict[str, set[str]] = {}
    for kind in DELAY_KINDS:
        out[kind] = {"kind"}
        for k in sorted(S._DELAY_KEYS - {"kind"}):
            raw = _set(_base(), "network.forward", {"kind": kind, k: values[k]})
            try:
                S.from_dict(raw)
            except S.ScenarioError as exc:
                if exc.key == f"network.forward.{k}" and "not used by kind" in exc.reason:
                    continue
            out[kind].add(k)
    return out


def test_delay_kind_keys_equal_the_validators(schema):
    assert _schema_kind_keys(schema) == _validator_kind_keys()


def test_schema_is_strict_about_delay_kinds(schema):
    ok = _set(_base(), "network.forward", {"kind": "random", "bound": 0.05, "rate": 0.2,
                                           "interval": 0.5})
    assert _validate(ok, schema) == []
    none_extra = _set(_base(), "network.forward", {"bound": 0.05})  # kind defaults to none
    assert _validate(none_extra, schema)
    with pytest.raises(S.ScenarioError, match="not used by kind"):
        S.from_dict(none_extra)


def test_chain_model_arms(schema):
    """Serial chains take q0/dq0/payloads, not planar2's physical parameters."""
    raw = _coverage_scenarios()[-1]
    assert _validate(raw, schema) == []
    bad = _set(raw, "plant.master", {"q0": [0.0] * 6, "m1": 1.0})
    assert _validate(bad, schema)
    with pytest.raises(S.ScenarioError):
        S.from_dict(bad)
    pay = _set(raw, "plant.master", {"q0": [0.0] * 6, "payload_mass": 0.5,
                                     "payload_com": [0.0, 0.0, 0.1]})
    assert _validate(pay, schema) == [] and math.isfinite(S.from_dict(pay).theta.sum())
