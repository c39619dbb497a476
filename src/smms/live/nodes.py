r"""The runtime's nodes: master, slave(s), gateway and netem as processes over Zenoh (issue 11).

Every robot node steps its own agents through :class:`smms.sim.agents.AgentKernels` — the
simulator's compiled kernels on the simulator's arrays — and does per step exactly what
:func:`smms.sim.local.run_local` does for it; no equation of the paper is restated here.

=========  ==================================================================================
role       per base step n (t_n → t_{n+1})
=========  ==================================================================================
master     take the picks released to it (newest per slave by step; the held mean kept as
           ``recv_sum += v − old``, eq. (2)'s x̂ average), one RK4 step, divergence screen,
           the communication trigger ι′_m ≥ 0 (Algorithm 2; ``etc``/``periodic``: every h) →
           send x̄_m, the control trigger ι_m ≥ 0 (Algorithm 1) → hold the new torque
slave      take the master's value released to it (newest by step) and the slave-side
           instants (the gateway's picks: x̄_si := x_si at that instant), one RK4 step per own
           slave, divergence screen, ι′_si ≥ 0 → report x_si with flag, ι_si ≥ 0 → new torque
gateway    at instant n (heartbeat via :func:`smms.laws.triggers.heartbeat_due`, or a slave's flag;
           ``etc``/``periodic``: every h): the protocol's pick i*_k among the present slaves
           (:class:`smms.live.gateway.Gateway` → :func:`smms.laws.network.tod_pick`) and forward
           x_{si*} (Algorithm 2)
netem      the wide-area link both ways (:mod:`smms.live.netem`): the scenario's delay model
           and ``[network.faults]`` (forward seed ``seed``, backward ``seed + 1``)
=========  ==================================================================================

Lockstep (``--lockstep``) maps the run to 2 + 2·n_steps lockstep steps: step 0 is the
initial phase (t = 0: every agent's first torque, the master's first send, every slave's first
report); base step n has its delivery phase ``1 + 2n`` (the netem releases what is due at t_n;
the gateway performs instant n) and its compute phase ``2 + 2n``; the last step
``1 + 2·n_steps`` is the gateway's final instant. Every packet that reaches a node is counted
for the clock's balance, accepted or rejected.

Real time (default): every node waits for ``START`` (the run's wall-clock epoch t0), then runs
:class:`smms.live.clock.RealtimeLoop` at 1/dt (the netem is event-driven); times on the wire
are run time t = wall − t0 (one machine, or synchronised clocks).

Each node writes ``<node>.mcap`` (:mod:`smms.live.recording`) and ``<node>.json`` (its report:
final states, events, log rows, loop timing, channel counters) into its output directory;
:func:`smms.live.merge.merge_reports` turns the reports into a :class:`smms.result.Result`.

Every process consumes the operator console's commands it is the contract's consumer of
(:mod:`smms.live.operator`), at a step boundary; its report lists what it applied and refused.

The modules: :mod:`smms.live.node` (the base :class:`Node`, :class:`NodeSpec`, channel
counters, reports), :mod:`smms.live.robot_nodes` (master, slave), :mod:`smms.live.medium_nodes`
(gateway, netem); this module re-exports them and runs a node (:func:`run_node`).
"""

from __future__ import annotations

import signal
import sys
import threading

from smms.exitcodes import STARTUP_SIGINT
from smms.live.medium_nodes import GatewayNode, NetemNode
from smms.live.messages import SessionKey
from smms.live.node import (
    LINGER,
    ROLES,
    Diverged,
    Node,
    NodeReport,
    NodeSpec,
    load_spec_scenario,
    lockstep_steps,
    node_id,
    node_name,
    read_reports,
)
from smms.live.robot_nodes import STATE_FIELDS, MasterNode, SlaveNode
from smms.live.slave_group import SlaveGroupNode
from smms.live.transport import TransportConfig

__all__ = ["LINGER", "NODE_CLASSES", "ROLES", "STATE_FIELDS", "Diverged", "GatewayNode",
           "MasterNode", "NetemNode", "Node", "NodeReport", "NodeSpec", "SlaveGroupNode",
           "SlaveNode",
           "load_spec_scenario", "lockstep_steps", "node_id", "node_name", "read_reports",
           "run_node"]

NODE_CLASSES = {"master": MasterNode, "slave": SlaveNode, "gateway": GatewayNode,
                "netem": NetemNode}


def run_node(spec: NodeSpec, key: SessionKey, transport: TransportConfig) -> int:
    """Build and run one node in this process (SIGINT/SIGTERM stop it cleanly, in every
    phase: a signal during start-up — loading kernels, opening the session — ends the node
    as soon as it is built, with no traceback); returns the exit code
    (:meth:`Node.exit_code`: 0 ok, 3 diverged, 130 interrupted, 143 stopped by SIGTERM,
    1 error). The node gets SIGTERM when its parent dies
    (:func:`smms.live.journal.die_with_parent`)."""
    import faulthandler
    import os

    from smms.live.journal import die_with_parent

    faulthandler.register(signal.SIGUSR1, all_threads=True)  # stack dump for a stuck node
    ppid = os.getppid()
    die_with_parent(signal.SIGTERM)
    box: list = []
    stop_signal: list[int] = []
    signalled = threading.Event()

    def handler(signum, frame) -> None:
        signalled.set()
        stop_signal.append(signum)
        if box:
            box[0].stop_signal = signum
            box[0].stop()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)
    if STARTUP_SIGINT.is_set():  # a Ctrl-C while starting whose KeyboardInterrupt was lost
        handler(signal.SIGINT, None)
    if os.getppid() != ppid:  # the parent died before the death signal was armed
        return 0
    cls = NODE_CLASSES[spec.role]
    if spec.role == "slave" and len(spec.slaves) > 1:  # a group: batched (smms.live.slave_group)
        cls = SlaveGroupNode
    node = cls(spec, key, transport)
    box.append(node)
    if signalled.is_set():  # stopped while starting: report it and end
        node.status, node.stop_signal = "interrupted", stop_signal[0]
        node.stop()
        node.finish()
        return node.exit_code()
    code = node.run()
    if node.status not in ("ok", "interrupted"):  # the reason on stderr too, not only in JSON
        why = node.error or (f"no START or clock within --timeout {spec.timeout:g} s" if
                             node.status == "error" else node.status)
        sys.stderr.write(f"smms node {spec.name}: {node.status}: {why} (report "
                         f"{spec.out / (spec.file_stem + '.json')})\n")
    return code
