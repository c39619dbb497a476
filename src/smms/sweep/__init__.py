"""Parameter sweeps over a grid of scenarios, run on Dask (``smms sweep SWEEP.toml``).

A sweep file (TOML, DESIGN §3) names a base scenario, a number of seeds, fixed overrides and
the varied keys; the grid is the product of the varied keys' values, and every grid point runs
once per seed. The whole file, and every grid point's scenario, is validated before any run
starts; errors are :class:`SweepError` (a :class:`~smms.scenario.ScenarioError`) naming the
sweep key (``vary.network.h``, ``seeds``, ``base``) and the reason.

Runs are grouped into chunks (many runs per Dask task); each task rebuilds its scenarios on the
worker from the base data and the per-run overrides and calls :func:`smms.batch.run_many`.
Finished chunks are written to ``OUT/partial/`` as they arrive, so an interrupted sweep resumes
without redoing finished ``(point, seed)`` runs; the final ``runs.csv`` / ``runs.parquet`` and
the plots are assembled from all parts. See ``docs/sweeps.md``.

Public API: :func:`run_sweep`, :func:`load_sweep`, :class:`Sweep`, :func:`load_runs`,
:func:`plot_sweep`, :class:`SweepError`, :class:`SweepOptionError`.

Modules (dependencies point down): :mod:`smms.sweep.execute` (running on Dask),
:mod:`smms.sweep.plots` (tables and plots), :mod:`smms.sweep.parts` (one task, the parts on
disk), :mod:`smms.sweep.spec` (the sweep file).
"""

from smms.sweep.execute import auto_chunk, run_sweep
from smms.sweep.parts import flatten_summary, load_runs, read_runs_csv, run_chunk
from smms.sweep.plots import clear_partial, plot_sweep, write_tables
from smms.sweep.spec import (
    CERT_COLUMNS,
    PLOT_METRICS,
    TIMING_COLUMNS,
    Sweep,
    SweepError,
    SweepOptionError,
    load_sweep,
    validate_sweep,
)

__all__ = ["CERT_COLUMNS", "PLOT_METRICS", "TIMING_COLUMNS", "Sweep", "SweepError",
           "SweepOptionError", "auto_chunk", "clear_partial", "flatten_summary", "load_runs",
           "load_sweep", "plot_sweep", "read_runs_csv", "run_chunk", "run_sweep",
           "validate_sweep", "write_tables"]
