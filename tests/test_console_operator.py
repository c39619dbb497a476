"""The operator console drives the master: a `target` command (the virtual haptic device of
docs/console.md) published on the run's Zenoh session is authenticated by the master node and
applied as the operator force f_m = K (q* − q_m) − D q̇_m through AgentKernels."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from smms.scenario import load_scenario
from smms.simulate import simulate

pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")


def test_console_target_pulls_the_master(tmp_path):
    from smms.console.commands import Commands
    from smms.live.run import LiveRun

    sc = load_scenario("paper-etc", {"duration": 0.6})
    q_star = sc.q0[0] + np.array([0.4, -0.3])
    free = simulate(sc)  # the same run without the operator (lockstep equals smms run)
    with LiveRun("paper-etc", ["duration=0.6"], lockstep=True, nodes_dir=tmp_path / "nodes",
                 record=False, timeout=120.0) as live:
        live.start()
        cmds = Commands(live.tr, live.run_name, live.key, n=sc.n, N=sc.N)
        clock = threading.Thread(target=live.run_clock, daemon=True)
        clock.start()  # the nodes subscribe once linked; the operator keeps holding the target
        while clock.is_alive():
            cmds.target(q_star.tolist(), stiffness=40.0, damping=2.0)
            time.sleep(0.05)
        clock.join(timeout=120)
        live.wait()
        res = live.result()
    assert res.summary["status"] == "ok"
    reports = res.summary["live"]["nodes"]
    master = next(v for k, v in reports.items() if k.startswith("master"))
    assert master["operator_targets"]["applied"] >= 1, master["operator_targets"]
    assert master["operator_targets"]["rejected"]["forged"] == 0
    d_live = np.linalg.norm(res.final_state[0, :2] - q_star)
    d_free = np.linalg.norm(free.final_state[0, :2] - q_star)
    assert d_live < 0.8 * d_free, (d_live, d_free)
