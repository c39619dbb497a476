"""The simulator: scenario → engine arrays → the compiled fixed-step loops.

==================  ==========================================================================
module              what
==================  ==========================================================================
``arrays``          the arrays both layouts share: network, books, trigger families, forces
``planar_state``    planar2's state in SIMD lanes (:class:`EngineState`, ``build_state``)
``chain_state``     any serial chain's state (:class:`ChainState`, ``build_chain_state``)
``build``           ``build_any``: the one entry point to both builders
``books``           the network bookkeeping, written once for both engines
``engine``          planar2's compiled loop (RK4 in ``lanes``)
``chain_engine``    the robot-generic compiled loop (per-agent kernels in ``chain_agent``)
``agents``          per-agent access to the kernels (the live nodes)
``local``           ``run_local``: every agent through ``agents`` in one process
==================  ==========================================================================

:func:`smms.simulate.simulate` is the front door; nothing here is imported by ``import smms``.
"""
