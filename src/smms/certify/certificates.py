"""The bridge between scenarios and the LMI certificates of :mod:`smms.certify.stability`.

* :func:`design_from_scenario` — the :class:`~smms.certify.stability.Design` a scenario implies
  (gains, delay bounds d and rate bounds p of both channels, h, thresholds c);
* :func:`certify_scenario` — the certificate of the scenario's theorem (etc and periodic →
  Theorem 1, etcom → Theorem 2), cached per design so sweeps and repeated runs pay once;
* :func:`joint_designs`, :func:`search_scenario` — per-joint gains: the closed loop's linear
  part is diagonal in the joints, so the LMIs (``⊗ I_n``) split into one scalar design per
  joint; every distinct joint design is certified (all must pass) and a search returns the
  minimum over joints, naming the joint that binds;
* :func:`certificate_weights` — the TOD weights Q_i for ``network.Q = "certificate"``;
* :func:`certified_status` — the ``certified`` block that ``smms run`` adds to a summary.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from smms.scenario import Scenario, ScenarioError


def theorem_for(scheme: str) -> int:
    """The theorem that covers a scheme: ``etc``/``periodic`` → 1, ``etcom`` → 2."""
    return 2 if scheme == "etcom" else 1


def _joint_kappa(sc: Scenario) -> np.ndarray | None:
    """``kappa_joint`` (A, n) when the scenario has it and it differs across joints, else None.

    Written with ``getattr`` so it works with scenarios that have no per-joint gains.
    """
    kj = getattr(sc, "kappa_joint", None)
    if kj is None:
        return None
    kj = np.asarray(kj, dtype=float)
    if kj.ndim != 2 or kj.shape[0] != sc.N + 1:
        raise ScenarioError("gains.kappa", f"per-joint gains must have shape (N + 1, n) = "
                            f"({sc.N + 1}, n), got {kj.shape}")
    return None if np.all(kj == kj[:, :1]) else kj


def design_from_scenario(sc: Scenario, joint: int | None = None):
    """The :class:`~smms.certify.stability.Design` of scenario ``sc``.

    Parameters
    ----------
    sc : Scenario
    joint : int, optional
        With per-joint gains (``sc.kappa_joint``, shape (N + 1, n)): the scalar design of this
        joint (0-based; ``n = 1``). Default: one design for all joints with
        ``kappa = min over joints`` (``sc.kappa``). That is exact for the combined
        certificate, because ``kappa`` enters the conditions only through
        ``kappa_z > sigma_z`` (eq. (eq:lmi_control_2)); the LMIs (lmi_c), (lmi_e) contain
        ``alpha``, ``beta``, ``c``, the delays and ``h`` only.

    References
    ----------
    Assumptions 1-2; Theorem 1 eqs. (lmi_c), (eq:lmi_control_2); Theorem 2 eq. (lmi_e).
    """
    from smms.certify.stability import Design

    kappa = np.asarray(sc.kappa, dtype=float)
    n = sc.n
    if joint is not None:
        kj = getattr(sc, "kappa_joint", None)
        kj = np.tile(kappa[:, None], (1, sc.n)) if kj is None else np.asarray(kj, dtype=float)
        if not (isinstance(joint, (int, np.integer)) and 0 <= joint < kj.shape[1]):
            raise ValueError(f"joint: must be an integer in [0, {kj.shape[1]}), got {joint!r}")
        kappa, n = kj[:, int(joint)], 1
    return Design(
        N=sc.N, alpha_m=float(sc.alpha[0]), beta_m=float(sc.beta[0]),
        alpha_s=np.asarray(sc.alpha[1:], dtype=float), beta_s=np.asarray(sc.beta[1:], dtype=float),
        d_m=float(sc.forward.bound), d_s=float(sc.backward.bound),
        p_m=float(sc.forward.rate), p_s=float(sc.backward.rate), h=sc.h,
        c_m=float(sc.c[0]), c_s=np.asarray(sc.c[1:], dtype=float),
        kappa=kappa,
        # κ > σ belongs to the control trigger of Algorithm 1; periodic and etcom have none
        sigma=np.asarray(sc.sigma, dtype=float) if sc.scheme == "etc" else None,
        n=n,
    )


def joint_designs(sc: Scenario) -> list[tuple[tuple[int, ...], Any]]:
    """The distinct scalar designs of the joints, each with the joints (0-based) it covers.

    Without per-joint gains (or when they are equal across joints): one entry, all joints,
    :func:`design_from_scenario` ``(sc)``. The LMIs do not depend on the number of joints
    (every block is a scalar times ``I_n``; docs/certificates.md), so a joint's design is the
    scalar (n = 1) one.
    """
    if _joint_kappa(sc) is None:
        return [(tuple(range(sc.n)), design_from_scenario(sc))]
    groups: dict[tuple, list[int]] = {}
    designs: dict[tuple, Any] = {}
    for k in range(sc.n):
        d = design_from_scenario(sc, joint=k)
        key = _key(d, 0, "")
        groups.setdefault(key, []).append(k)
        designs.setdefault(key, d)
    return [(tuple(js), designs[key]) for key, js in groups.items()]


def _joints_label(joints: tuple[int, ...]) -> str:
    return ("joint " if len(joints) == 1 else "joints ") + ", ".join(str(j + 1) for j in joints)


def _key(design, theorem: int, method: str) -> tuple:
    def t(a):
        return None if a is None else tuple(np.atleast_1d(np.asarray(a, dtype=float)).tolist())

    return (design.N, design.alpha_m, design.beta_m, t(design.alpha_s), t(design.beta_s),
            design.d_m, design.d_s, design.p_m, design.p_s, design.h, design.c_m,
            t(design.c_s), t(design.kappa), t(design.sigma), design.n, theorem, method)


_CACHE: dict[tuple, Any] = {}
_CACHE_MAX = 4096


def _certify_cached(design, theorem: int, method: str):
    from smms.certify.stability import certify

    key = _key(design, theorem, method)
    if key not in _CACHE:
        if len(_CACHE) >= _CACHE_MAX:
            _CACHE.clear()
        _CACHE[key] = certify(design, theorem=theorem, method=method)
    return _CACHE[key]


_RANK = {"infeasible": 0, "unknown": 1, "feasible": 2}


def certify_scenario(sc: Scenario, theorem: int | None = None, method: str = "auto"):
    """Certificate of ``sc`` under its scheme's theorem (cached per design parameters).

    With per-joint gains that differ across joints, every distinct joint design
    (:func:`joint_designs`) is certified; the scenario is certified only if all are. The
    certificate returned is that of the binding joint (the first that fails, else the one with
    the largest, i.e. least negative, margin), with a note naming it and the status of every
    joint group.

    References
    ----------
    Lemma 1 eq. (LMI_v); Theorem 1 eqs. (lmi_c), (eq:lmi_control_2); Theorem 2 eq. (lmi_e).
    """
    theorem = theorem_for(sc.scheme) if theorem is None else theorem
    groups = joint_designs(sc)
    if len(groups) == 1:
        return _certify_cached(groups[0][1], theorem, method)
    certs = [(js, _certify_cached(d, theorem, method)) for js, d in groups]
    js, bind = min(certs, key=lambda jc: (_RANK[jc[1].status], -np.nan_to_num(jc[1].margin)))
    per = "; ".join(f"{_joints_label(j)}: {c.status}" for j, c in certs)
    out = dataclasses.replace(bind, notes=[*bind.notes, f"per-joint gains: {per}; "
                                           f"binding: {_joints_label(js)}"])
    if not bind.feasible:
        out.reason = f"{_joints_label(js)}: {bind.reason}"
    return out


def search_scenario(sc: Scenario, what: str = "h", theorem: int | None = None,
                    method: str = "auto", **kw: Any):
    """Largest certified ``h``, delay bound or ``c`` of ``sc``, over all joints.

    Runs :func:`smms.certify.search.max_h` / ``max_delay`` / ``max_c`` (keyword arguments ``kw``
    passed on) on every distinct joint design (:func:`joint_designs`) and returns the
    :class:`~smms.certify.stability.SearchResult` with the smallest value (a joint with no certified
    value binds first), with a note naming the binding joint(s). Joint designs that differ only
    in ``kappa`` share one search (``kappa`` enters only ``kappa > sigma``, checked per joint).

    Parameters
    ----------
    what : {"h", "delay", "c"}
    theorem : {1, 2}, optional
        Default: the scheme's theorem (:func:`theorem_for`); ``"c"`` needs Theorem 2.
    """
    from smms.certify import search, stability

    theorem = theorem_for(sc.scheme) if theorem is None else theorem
    if what not in ("h", "delay", "c"):
        raise ValueError(f"what: expected 'h', 'delay' or 'c', got {what!r}")
    if what == "c" and theorem != 2:
        raise ValueError("what = 'c': the threshold c enters Theorem 2 only (theorem=2)")
    groups = joint_designs(sc)
    results = []
    done: dict[tuple, Any] = {}  # joints whose designs differ only in kappa share the search
    for js, d in groups:
        bad, _ = stability._kappa_check(d) if theorem == 1 else (None, None)
        lmi_key = _key(d.replace(kappa=None), theorem, method)
        if not bad and lmi_key in done:
            results.append((js, done[lmi_key]))
            continue
        if what == "h":
            r = search.max_h(d, theorem, method, **kw)
        elif what == "delay":
            r = search.max_delay(d, theorem, method, **kw)
        else:
            r = search.max_c(d, method, **kw)
        if not bad:
            done[lmi_key] = r
        results.append((js, r))
    if len(results) == 1:
        return results[0][1]
    js, best = min(results, key=lambda jr: (np.isfinite(jr[1].value), np.nan_to_num(jr[1].value)))
    tied = [j for j, r in results if r.value == best.value or
            (np.isnan(r.value) and np.isnan(best.value))]
    per = "; ".join(f"{_joints_label(j)}: {r.value:.6g} ({r.status})" for j, r in results)
    binding = tuple(sorted(k for j in tied for k in j))
    return dataclasses.replace(best, notes=[*best.notes, f"per-joint gains: {per}; "
                                            f"binding: {_joints_label(binding)}"])


def certificate_weights(sc: Scenario) -> tuple[np.ndarray, dict[str, Any]]:
    """TOD weights Q_i from the certificate of ``sc`` (``network.Q = "certificate"``).

    Raises
    ------
    ScenarioError
        ``network.Q`` when the scenario is not certified (no certificate, no weights).
    """
    cert = certify_scenario(sc)
    if not cert.feasible or cert.Q is None:
        raise ScenarioError("network.Q", f"'certificate' needs a feasible certificate, but "
                            f"Theorem {cert.theorem} is {cert.status}: {cert.reason}")
    return np.asarray(cert.Q, dtype=float), {"theorem": cert.theorem, "status": cert.status,
                                              "margin": cert.margin, "method": cert.method}


_FAMILY_NOTE = {
    "dynamic": "between events the static guard may be positive up to η/θ_η",
    "mixed": "the absolute floor leaves a bounded residual: practical, not asymptotic, "
             "synchronization",
    "regularized": "within τ_min of an event the guard is not checked",
}


#: what ``smms certify`` and a run's summary say for ``trigger.hold = "model"``
HOLD_MODEL_NOTE = (
    "trigger.hold = 'model': only Y θ̂(t_k) is held and −κ r is applied continuously, so "
    "ε_z ≡ 0 in the closed loop (closed-loop_v_c) and in the trigger ι_z (eq:event_iota1); "
    "Theorem 1's proof holds unchanged with ε_z = 0 (its bound r_zᵀ(ρ_z + κ_z ε_z) ≤ "
    "|r_z|(|ρ_z| + κ_z|ε_z|) becomes r_zᵀρ_z ≤ |r_z||ρ_z|, and the Zeno bound uses "
    "σ_z = ρ_z): the same LMIs and κ_z > σ_z certify it (docs/certificates.md)")


def hold_note(sc: Scenario) -> str | None:
    """:data:`HOLD_MODEL_NOTE` when the scenario holds only the model term, else None."""
    tr = sc.data.get("trigger", {})
    return HOLD_MODEL_NOTE if tr.get("hold", "torque") == "model" else None


def certified_status(sc: Scenario) -> dict[str, Any]:
    """``{"certified": bool, "theorem", "status", "margin", "reason"}`` for a run's summary
    (plus ``note`` with ``trigger.hold = "model"``: :data:`HOLD_MODEL_NOTE`)."""
    out = _certified_status(sc)
    note = hold_note(sc)
    if note is not None:
        out["note"] = note
    return out


#: what a run's summary says for ``controller.kind = "pd"``
PD_NOTE = ("controller.kind = 'pd' is the P+d baseline (the paper's reference li2019bilateral), "
           "not the controller Theorems 1–2 are about; its own stability conditions (delay-"
           "dependent damping bounds) are not checked here")


def _certified_status(sc: Scenario) -> dict[str, Any]:
    theorem = theorem_for(sc.scheme)
    if sc.data.get("controller", {}).get("kind", "paper") == "pd":
        return {"certified": None, "theorem": theorem, "status": "not covered",
                "margin": None, "reason": PD_NOTE}
    tr = sc.data["trigger"]
    key, kind = (("trigger.comm_kind", tr["comm_kind"]) if sc.scheme == "etcom"
                 else ("trigger.kind", tr["kind"]))
    if sc.scheme != "periodic" and kind != "paper":
        return {"certified": None, "theorem": theorem, "status": "not covered",
                "margin": None,
                "reason": f"{key} = '{kind}' is not covered by Theorem {theorem}: its proof "
                f"uses the paper's trigger inequality between events, which the {kind} "
                f"family does not keep ({_FAMILY_NOTE[kind]}); certify the same gains with "
                f"{key} = 'paper' for the paper's guarantee"}
    if sc.scheme == "etcom" and not sc.data["network"]["heartbeat"]:
        return {"certified": False, "theorem": theorem, "status": "not applicable",
                "margin": None, "reason": "network.heartbeat = false: the transmission interval "
                "is not bounded by h, so Assumption 2 is not enforced"}
    try:
        cert = certify_scenario(sc, theorem)
    except Exception as exc:  # a solver crash must not lose the run
        return {"certified": False, "theorem": theorem, "status": "unknown", "margin": None,
                "reason": f"certificate failed: {exc}"}
    return {"certified": bool(cert.feasible), "theorem": theorem, "status": cert.status,
            "margin": cert.margin, "reason": cert.reason or ""}
