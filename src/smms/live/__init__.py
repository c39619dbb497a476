"""The live runtime: the paper's master, slaves, shared medium and wide-area link as networked
processes over Zenoh (issue 11).

Modules (dependencies point down):

* :mod:`smms.live.cli` — ``smms live`` / ``smms node`` (``add_live_commands``), and
  ``python -m smms.live``;
* :mod:`smms.live.run` — :class:`~smms.live.run.LiveRun` (every node as a process on this
  machine, the coordinator);
* :mod:`smms.live.merge` — node reports → ``smms.result.Result`` (``merge_reports``);
* :mod:`smms.live.foxglove` — the Foxglove live view (``--foxglove``);
* :mod:`smms.live.nodes` — runs a node; the nodes themselves: :mod:`smms.live.node` (base,
  spec, reports), :mod:`smms.live.robot_nodes` (master, slaves, through
  :class:`smms.sim.agents.AgentKernels`), :mod:`smms.live.medium_nodes` (gateway, netem);
* :mod:`smms.live.operator` — the console's commands in the processes (inbox, pause);
* :mod:`smms.live.status` — the loops' status packets (deadline misses while running);

* :mod:`smms.live.messages` — binary wire format, HMAC-SHA256, anti-replay receiver;
* :mod:`smms.live.netem` — the wide-area link at application level (delay model, loss,
  duplication, reordering, corruption), pure logic plus a Zenoh forwarder;
* :mod:`smms.live.gateway` — the slave side's shared medium (protocol picks, absence);
* :mod:`smms.live.coordinator` — the lockstep virtual clock (coordinator/node) and the
  real-time ``START``;
* :mod:`smms.live.clock` — the real-time loop (``RealtimeLoop``);
* :mod:`smms.live.recording` — MCAP recording and reading;
* :mod:`smms.live.transport` — Zenoh sessions, key expressions, message publishers.

Importing this package imports neither Zenoh nor MCAP; the modules that need them import them
inside the functions that do (install the ``live`` extra).
"""
