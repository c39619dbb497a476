"""The live runtime: the paper's master, slaves, shared medium and wide-area link as networked
processes over Zenoh (issue 11).

Modules (dependencies point down):

* :mod:`smms.live.cli` — ``smms live`` / ``smms node`` (``add_live_commands``), and
  ``python -m smms.live``;
* :mod:`smms.live.run` — :class:`~smms.live.run.LiveRun` (every node as a process on this
  machine, the coordinator) and ``merge_reports`` (node reports → ``smms.result.Result``);
* :mod:`smms.live.nodes` — the master, slave, gateway and netem nodes (through
  :class:`smms.agents.AgentKernels`);

* :mod:`smms.live.messages` — binary wire format, HMAC-SHA256, anti-replay receiver;
* :mod:`smms.live.netem` — the wide-area link at application level (delay model, loss,
  duplication, reordering, corruption), pure logic plus a Zenoh forwarder;
* :mod:`smms.live.gateway` — the slave side's shared medium (protocol picks, absence);
* :mod:`smms.live.clock` — lockstep virtual clock (coordinator/node) and real-time loop;
* :mod:`smms.live.recording` — MCAP recording and reading;
* :mod:`smms.live.transport` — Zenoh sessions, key expressions, message publishers.

Importing this package imports neither Zenoh nor MCAP; the modules that need them import them
inside the functions that do (install the ``live`` extra).
"""
