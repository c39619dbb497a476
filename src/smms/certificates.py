"""The bridge between scenarios and the LMI certificates of :mod:`smms.stability`.

* :func:`design_from_scenario` — the :class:`~smms.stability.Design` a scenario implies
  (gains, delay bounds d and rate bounds p of both channels, h, thresholds c);
* :func:`certify_scenario` — the certificate of the scenario's theorem (etc and periodic →
  Theorem 1, etcom → Theorem 2), cached per design so sweeps and repeated runs pay once;
* :func:`certificate_weights` — the TOD weights Q_i for ``network.Q = "certificate"``;
* :func:`certified_status` — the ``certified`` block that ``smms run`` adds to a summary.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from smms.scenario import Scenario, ScenarioError


def theorem_for(scheme: str) -> int:
    """The theorem that covers a scheme: ``etc``/``periodic`` → 1, ``etcom`` → 2."""
    return 2 if scheme == "etcom" else 1


def design_from_scenario(sc: Scenario):
    """The :class:`~smms.stability.Design` of scenario ``sc``."""
    from smms.stability import Design

    return Design(
        N=sc.N, alpha_m=float(sc.alpha[0]), beta_m=float(sc.beta[0]),
        alpha_s=np.asarray(sc.alpha[1:], dtype=float), beta_s=np.asarray(sc.beta[1:], dtype=float),
        d_m=float(sc.forward.bound), d_s=float(sc.backward.bound),
        p_m=float(sc.forward.rate), p_s=float(sc.backward.rate), h=sc.h,
        c_m=float(sc.c[0]), c_s=np.asarray(sc.c[1:], dtype=float),
        kappa=np.asarray(sc.kappa, dtype=float),
        # κ > σ belongs to the control trigger of Algorithm 1; periodic and etcom have none
        sigma=np.asarray(sc.sigma, dtype=float) if sc.scheme == "etc" else None,
        n=sc.n,
    )


def _key(design, theorem: int, method: str) -> tuple:
    def t(a):
        return None if a is None else tuple(np.atleast_1d(np.asarray(a, dtype=float)).tolist())

    return (design.N, design.alpha_m, design.beta_m, t(design.alpha_s), t(design.beta_s),
            design.d_m, design.d_s, design.p_m, design.p_s, design.h, design.c_m,
            t(design.c_s), t(design.kappa), t(design.sigma), design.n, theorem, method)


_CACHE: dict[tuple, Any] = {}
_CACHE_MAX = 4096


def certify_scenario(sc: Scenario, theorem: int | None = None, method: str = "auto"):
    """Certificate of ``sc`` under its scheme's theorem (cached per design parameters)."""
    from smms.stability import certify

    theorem = theorem_for(sc.scheme) if theorem is None else theorem
    design = design_from_scenario(sc)
    key = _key(design, theorem, method)
    if key not in _CACHE:
        if len(_CACHE) >= _CACHE_MAX:
            _CACHE.clear()
        _CACHE[key] = certify(design, theorem=theorem, method=method)
    return _CACHE[key]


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


def certified_status(sc: Scenario) -> dict[str, Any]:
    """``{"certified": bool, "theorem", "status", "margin", "reason"}`` for a run's summary."""
    theorem = theorem_for(sc.scheme)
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
