"""The paper's per-agent laws as pure compiled kernels over float64 arrays.

``observers`` (virtual systems, eqs. (virtual_m_c), (virtual_si_c)), ``control`` (the adaptive
controller and adaptation law), ``triggers`` (Algorithm 1's control trigger, Algorithm 2's
communication trigger, the periodic and heartbeat rules, the trigger families) and ``network``
(delay models, the delayed-hold ring buffer, the TOD / Round-Robin / random picks). Both
engines (:mod:`smms.sim`) and the live nodes (:mod:`smms.live`) call these same functions.
"""
