"""Sync error of a live run against the packet-loss rate of the emulated wide-area link.

Runs ``paper-etc`` (N = 3, sine delays both ways) as six processes over Zenoh on loopback with
``network.faults.loss`` = 0, 5, 10, 20 % on both links, and prints per rate the final and RMS
sync error, the transmissions, the packets the netem dropped, and the real-time deadline
misses. ``--lockstep`` uses the virtual clock instead (deterministic for the seed: the same
rate gives the same numbers on any machine; slower, ≈ 7 ms per lockstep step here).

    python benchmarks/live_loss_sweep.py [--duration 5] [--lockstep] [--rates 0,0.05,0.1,0.2]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path


def sweep(rates: list[float], duration: float, lockstep: bool) -> list[dict]:
    """One live run per loss rate; returns a row of numbers per rate."""
    from smms.live.run import LiveRun

    rows = []
    for loss in rates:
        with tempfile.TemporaryDirectory(prefix="smms-sweep-") as tmp:
            live = LiveRun("paper-etc", [f"duration={duration!r}",
                                         f"network.faults.loss={loss!r}"],
                           lockstep=lockstep, nodes_dir=Path(tmp) / "nodes", record=False,
                           timeout=120.0)
            try:
                live.start()
                live.run_clock()
                live.wait(120.0)
            finally:
                live.close()
            s = live.result().summary
        lv = s["live"]
        links = lv["links"]
        rows.append({
            "loss": loss, "status": s["status"], "final_sync_error": s["final_sync_error"],
            "sync_error_rms": s["sync_error_rms"], "settling_time": s["settling_time"],
            "forward_sent": s["transmissions"]["forward"],
            "backward_sent": s["transmissions"]["backward"],
            "lost": links["forward"]["lost"] + links["backward"]["lost"],
            "deadline_misses": lv["deadline_misses"],
            "robot_steps": sum(v["loop"]["steps"] for v in lv["nodes"].values() if v["loop"]),
        })
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--lockstep", action="store_true")
    ap.add_argument("--rates", default="0,0.05,0.1,0.2")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    rates = [float(r) for r in a.rates.split(",")]
    rows = sweep(rates, a.duration, a.lockstep)
    if a.json:
        json.dump(rows, sys.stdout, indent=1)
        return 0
    print(f"paper-etc, N = 3, {a.duration:g} s, {'lockstep' if a.lockstep else 'real time'}")
    print("loss   final sync   RMS sync   fwd sent  bwd sent  lost  deadline misses")
    for r in rows:
        miss = "-" if r["deadline_misses"] is None else \
            f"{r['deadline_misses']} / {r['robot_steps']}"
        print(f"{100 * r['loss']:4.0f} %  {r['final_sync_error']:.4f}     "
              f"{r['sync_error_rms']:.4f}    {r['forward_sent']:6d}    {r['backward_sent']:6d}"
              f"  {r['lost']:4d}  {miss}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
