"""Benchmark of the LMI certificates (``smms.certify.stability``).

Run: ``python benchmarks/bench_certify.py [--json OUT.json] [--full-timeout 60]``.

Measures: one certificate for identical slaves (method "symmetric") at N = 2, 10, 1000, 10**6
(target <= 50 ms); one certificate for 1000 heterogeneous slaves ("reduced", target <= 5 s); a
max-h search for 100 heterogeneous slaves (target <= 30 s); max-h searches (widening bracket)
for N = 10**3, 10**4, 10**5 identical slaves with the paper-etc gains (target <= 3 s each); the
full-matrix cvxpy formulation (method "full", n = 2) at N = 10, 20, 50 in a subprocess with a
time and memory limit, and its ratio to the reduced form; max h against N from 2 to 10**5
(paper-etc gains) with the fitted growth laws (``smms.certify.search.max_h_versus_N``), and for the
gains of golden case 1 (/work/shared/reference/certify-golden.json).
"""

from __future__ import annotations

import argparse
import datetime
import json
import multiprocessing as mp
import os
import platform
import time

import numpy as np

from smms.certify.search import max_h, max_h_versus_N
from smms.certify.stability import Design, certify

GOLDEN1 = dict(alpha_m=6.0, alpha_s=6.0, beta_m=3.0, beta_s=3.0, d_m=0.05, d_s=0.05, p_m=0.0,
               p_s=0.1)
# src/smms/presets/paper-etc.toml: sine delays, bounds 0.05 / 0.08 s, periods 2 / 3 s
PAPER_ETC = dict(alpha_m=8.0, alpha_s=8.0, beta_m=4.0, beta_s=4.0, d_m=0.05, d_s=0.08,
                 p_m=np.pi * 0.05 / 2, p_s=np.pi * 0.08 / 3)


def _hetero(N: int, h: float, seed: int = 0) -> Design:
    rng = np.random.default_rng(seed)
    return Design(N=N, alpha_m=15.0, beta_m=2.0, alpha_s=rng.uniform(10, 14, N),
                  beta_s=rng.uniform(2, 3, N), d_m=0.02, d_s=0.04, p_m=0.0, p_s=0.2, h=h)


def _best_of(fn, repeat: int = 3) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def _full_worker(N: int, h: float, q: mp.Queue) -> None:
    try:
        import resource

        lim = 6 * 1024**3
        resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
        t = time.perf_counter()
        c = certify(_hetero(N, h), method="full", fallback=None, diagnose=False)
        q.put({"status": c.status, "time_s": time.perf_counter() - t})
    except MemoryError:
        q.put({"status": "out of memory (6 GB limit)", "time_s": None})
    except Exception as exc:  # report anything else and keep the benchmark going
        q.put({"status": f"error: {type(exc).__name__}", "time_s": None})


def _run_full(N: int, h: float, timeout: float) -> dict:
    q: mp.Queue = mp.get_context("fork").Queue()
    p = mp.get_context("fork").Process(target=_full_worker, args=(N, h, q))
    t = time.perf_counter()
    p.start()
    p.join(timeout)
    if p.is_alive():
        p.terminate()
        p.join()
        return {"status": f"timeout ({timeout:.0f} s)", "time_s": None}
    if q.empty():
        return {"status": f"crashed (exit code {p.exitcode})", "time_s": time.perf_counter() - t}
    return q.get()


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="OUT", help="write the results as JSON to OUT")
    ap.add_argument("--full-timeout", type=float, default=60.0)
    args = ap.parse_args(argv)
    res: dict = {
        "machine": f"{platform.node()} {platform.processor() or platform.machine()} "
                   f"{os.cpu_count()} cpus, Python {platform.python_version()}",
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
    }
    print(f"# bench_certify  {res['machine']}  {res['date']}")

    print("\n## identical slaves, one certificate (symmetric), target <= 50 ms")
    print(f"{'N':>9} {'h':>8} {'status':>11} {'best of 3 [ms]':>15}")
    rows = []
    for N in (2, 10, 1000, 10**6):
        h = {2: 0.5, 10: 0.05}.get(N, 1e-3)
        d = Design.identical(N, h=h, **GOLDEN1)
        t, c = _best_of(lambda d=d: certify(d, diagnose=False))
        rows.append({"N": N, "h": h, "status": c.status, "time_ms": 1e3 * t})
        print(f"{N:>9} {h:>8g} {c.status:>11} {1e3 * t:>15.1f}")
    res["identical"] = rows

    print("\n## 1000 heterogeneous slaves, one certificate (reduced), target <= 5 s")
    res["hetero1000"] = []
    for h, margin in ((1e-5, 1e-6), (1e-4, 1e-6)):
        t, c = _best_of(lambda h=h, m=margin: certify(_hetero(1000, h), margin=m,
                                                      diagnose=False), 1)
        res["hetero1000"].append({"h": h, "margin": margin, "status": c.status, "time_s": t})
        print(f"h = {h:g}, margin {margin:g}: {c.status}, {t:.2f} s")
    d100 = _hetero(100, 1e-3)
    t, c = _best_of(lambda: certify(d100, diagnose=False), 1)
    print(f"(N = 100, h = 1e-3: {c.status}, {t:.3f} s)")

    print("\n## max-h search, 100 heterogeneous slaves (reduced), target <= 30 s")
    t0 = time.perf_counter()
    r = max_h(d100)
    t = time.perf_counter() - t0
    res["maxh100"] = {"max_h": r.value, "tol": r.tol, "evaluations": r.evaluations, "time_s": t}
    print(f"max h = {r.value:.9g} (tol {r.tol:.2g}, {r.evaluations} certificates) in {t:.2f} s")

    print("\n## max-h search (widening bracket), identical slaves, paper-etc gains, target <= 3 s")
    print(f"{'N':>7} {'max h':>14} {'solves':>7} {'time [s]':>9}")
    big = []
    for N in (10**3, 10**4, 10**5):
        d = Design.identical(N, h=0.02, **PAPER_ETC)
        t0 = time.perf_counter()
        r = max_h(d)
        t = time.perf_counter() - t0
        big.append({"N": N, "max_h": r.value, "status": r.status, "evaluations": r.evaluations,
                    "time_s": t})
        print(f"{N:>7} {r.value:>14.9g} {r.evaluations:>7} {t:>9.2f}")
    res["maxh_large_N"] = big

    print("\n## full-matrix formulation (n = 2) vs reduced, heterogeneous, h = 1e-3")
    print(f"{'N':>4} {'full status':>28} {'full [s]':>9} {'reduced [s]':>12} {'ratio':>8}")
    full_rows = []
    for N in (10, 20, 50):
        d = _hetero(N, 1e-3)
        tr, cr = _best_of(lambda d=d: certify(d, diagnose=False), 3)
        f = _run_full(N, 1e-3, args.full_timeout)
        ratio = f["time_s"] / tr if f["time_s"] else None
        full_rows.append({"N": N, "full": f, "reduced_s": tr, "reduced_status": cr.status,
                          "ratio": ratio})
        fs = f"{f['time_s']:.2f}" if f["time_s"] else "-"
        rs = f"{ratio:.0f}" if ratio else "-"
        print(f"{N:>4} {f['status']:>28} {fs:>9} {tr:>12.4f} {rs:>8}")
        if f["time_s"] is None:
            break
    res["full"] = full_rows

    print("\n## max h against N = 2..1e5, paper-etc gains (Theorem 1, relative margin 1e-6)")
    Ns = np.unique(np.round(np.geomspace(2, 1e5, 25)).astype(int))
    t0 = time.perf_counter()
    sc = max_h_versus_N(Design.identical(3, h=0.02, **PAPER_ETC), Ns)
    print(f"{len(Ns)} searches in {time.perf_counter() - t0:.1f} s")
    for fit, label in ((sc.fit, "all N"), (sc.fit_large, "N >= 100")):
        for law in fit["laws"]:
            print(f"  {label:>8}: h = {law['a']:.5g} * {law['law'][2:].replace('^b', '')}"
                  f"^{law['b']:.5f}  rms {law['rms_log10_residual']:.2g} decades, "
                  f"max |rel residual| {law['max_rel_residual']:.2g}")
    res["max_h_vs_N_paper_etc"] = sc.to_dict()

    print("\n## max h against N, golden case 1 gains (Theorem 1, margin 1e-6)")
    print(f"{'N':>4} {'max h':>14} {'time [s]':>9}")
    table = []
    for N in (2, 3, 5, 10, 20, 50, 100):
        t0 = time.perf_counter()
        r = max_h(Design.identical(N, h=0.1, **GOLDEN1))
        table.append({"N": N, "max_h": r.value, "tol": r.tol})
        print(f"{N:>4} {r.value:>14.9g} {time.perf_counter() - t0:>9.2f}")
    res["max_h_vs_N"] = table

    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)
        print(f"\nwrote {args.json}")
    return res


if __name__ == "__main__":
    main()
