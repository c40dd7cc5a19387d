"""Benchmarks of Section VI: Table II, the real-time factor of Fig. 7, and the QP backends.

Four commands (``python -m hompc bench ...``), each printing a table and,
with ``--json OUT``, writing a list of plain records:

* ``table2``: the four Table II scenarios (V-A1, V-A2, V-B1 with six unicycles,
  V-B2 formation first), hierarchical and weighted, whole closed-loop runs.
  ``setup_s`` and ``solve_s`` are the sums over the run of
  :attr:`hompc.mpc.StepResult.setup_time` (everything from the measured state
  to the QP data: nominal rollout, linearisation, every task's rows) and
  :attr:`~hompc.mpc.StepResult.solve_time` (the hierarchy or the weighted QP).
  This is the honest split: the authors' "setup" timer left out building the task
  matrices. ``step_median_ms`` is the median of
  :attr:`~hompc.mpc.StepResult.step_time`, the whole step from the measured state
  to the applied input (setup, solve, and the plan read from the solution).
  Medians over ``--repeats`` runs; the paper's values and the issue's
  targets are printed beside them (the authors' implementation: ``authors``).
* ``rtf``: Fig. 7 extended. Coverage (V-B1) with omnidirectional robots in
  ``[-20, 20]^2``, MPC at 20 Hz; for each cell ``(n_r, n_c)`` a closed loop of
  ``--warmup`` untimed steps and ``--steps`` timed ones. RTF = median time of
  one :meth:`hompc.HOMPC.step` (measured state to applied input) / 0.05 s.
  Peak RSS is the high-water mark of the fresh process that ran the cell. A
  cell that exceeds ``--budget`` seconds is stopped and reported as
  ``over budget`` with what it managed (never dropped).
* ``rtf --scenario circle-swap`` (beyond the paper, :mod:`~hompc.bench.swap`): whole runs of
  the antipodal circle swap, a fleet coupled by collision avoidance between every pair, one
  case per ``(n_r, fleet, method, seed)``: step percentiles over the run and over its crowded
  phase, the collision rows kept by the reach bound, ``check_priority()`` on every step, the
  KPIs, and the log-log growth of the crowded-phase cost in ``N``. ``--json`` writes a document
  (records, growth fits, the issue's targets) and a side ``.npz`` of per-step arrays, each case
  as soon as it ends; ``--merge`` replaces cases in an existing one, ``--skip-done`` leaves out
  the cases it already has as complete runs.
* ``authors``: hompc beside the authors' public implementation, run by their own
  interpreter in a subprocess (:mod:`~hompc.bench.authors`): the same initial states,
  whole closed-loop runs of both in one session, the trajectories compared.
  It needs their checkout (``--python``, ``--pythonpath``).
* ``solvers``: every registered backend, plus DAQP's native hierarchical mode
  (:func:`hompc.backends.daqp_backend.solve_hierarchy_daqp`), on the same
  problem sets (random hierarchies, the planar examples, hierarchies captured
  from closed-loop MPC runs of each scenario): time per hierarchy and per-level
  agreement with the cvxpy backend (:func:`hompc.check.level_disagreement`).

Every case runs in a fresh Python process started by the worker that picked it
up, with ``OPENBLAS_NUM_THREADS=MKL_NUM_THREADS=OMP_NUM_THREADS=1``: timings do
not depend on what ran before, peak memory is per case, and a case over budget
can be stopped by its process id. Cases are spread over ``--workers`` joblib
processes, or, with ``--scheduler ADDRESS``, over a Dask cluster through
joblib's Dask backend (same code path). Each record carries the machine and
the package versions of the process that measured it.

Modules:

* :mod:`~hompc.bench.machine`: machine, package versions, peak memory of a process;
* :mod:`~hompc.bench.runner`: one case in a fresh process (:func:`run_case`), many of them
  on joblib or Dask (:func:`sweep`);
* :mod:`~hompc.bench.problems`: the controllers and problem sets being measured;
* :mod:`~hompc.bench.table2`, :mod:`~hompc.bench.rtf`, :mod:`~hompc.bench.swap`,
  :mod:`~hompc.bench.solvers`: the benchmarks (cases, the child that measures one, the records);
* :mod:`~hompc.bench.authors` and its driver :mod:`~hompc.bench.authors_driver` (run by the
  authors' interpreter): the side-by-side benchmark;
* :mod:`~hompc.bench.tables`: their printed tables;
* :mod:`~hompc.bench.ablation`: the step profile and the ablations of chapter 7;
* :mod:`~hompc.bench.cli`: the ``bench`` command line (``python -m hompc bench`` or
  ``python -m hompc.bench``).

Every public name of these modules is importable from ``hompc.bench``.
"""

from hompc.bench.ablation import WHOLE_SVD_MAX_COLUMNS, fast_path_ablation, profile_step, split_ablation
from hompc.bench.authors import AUTHORS_CASES, ReplayCascadeEnds, bench_authors
from hompc.bench.cli import add_parser, main, run_command
from hompc.bench.machine import THREAD_ENV, machine_info, package_versions
from hompc.bench.problems import (
    COVERAGE_AREA,
    MPC_RATE_HZ,
    MPC_SETS,
    RTF_START_BOX_M,
    capture_hierarchies,
    coverage_mpc,
    problem_set,
    scenario_controller,
)
from hompc.bench.rtf import AUTHORS_RTF, RTF_HORIZONS, RTF_ROBOTS, TARGET_RTF, bench_rtf
from hompc.bench.runner import run_case, sweep
from hompc.bench.solvers import DAQP_HIERARCHICAL, SOLVER_BACKENDS, bench_solvers
from hompc.bench.swap import (
    CROWDED_DEFINITION,
    SWAP_FLEETS,
    SWAP_METHODS,
    SWAP_ROBOTS,
    TARGET_SWAP,
    bench_swap,
    growth_fit,
    load_swap,
    write_swap,
)
from hompc.bench.table2 import (
    PAPER_TABLE2,
    TABLE2_CASES,
    TABLE2_LABELS,
    TARGET_TABLE2_RUN_S,
    TARGET_VB2_STEP_MS,
    bench_table2,
)
from hompc.bench.tables import format_authors, format_rtf, format_solvers, format_swap, format_table2

__all__ = [
    # settings, reference values and targets
    "THREAD_ENV",
    "MPC_RATE_HZ",
    "COVERAGE_AREA",
    "RTF_START_BOX_M",
    "RTF_ROBOTS",
    "RTF_HORIZONS",
    "TABLE2_CASES",
    "TABLE2_LABELS",
    "PAPER_TABLE2",
    "TARGET_TABLE2_RUN_S",
    "TARGET_VB2_STEP_MS",
    "AUTHORS_RTF",
    "TARGET_RTF",
    "SWAP_ROBOTS",
    "SWAP_FLEETS",
    "SWAP_METHODS",
    "TARGET_SWAP",
    "CROWDED_DEFINITION",
    "SOLVER_BACKENDS",
    "AUTHORS_CASES",
    "DAQP_HIERARCHICAL",
    "MPC_SETS",
    "WHOLE_SVD_MAX_COLUMNS",
    # machine and running cases
    "machine_info",
    "package_versions",
    "run_case",
    "sweep",
    # the three benchmarks and their tables
    "bench_table2",
    "bench_rtf",
    "bench_swap",
    "bench_solvers",
    "bench_authors",
    "ReplayCascadeEnds",
    "format_authors",
    "format_table2",
    "format_rtf",
    "format_swap",
    "format_solvers",
    # controllers and problem sets
    "coverage_mpc",
    "scenario_controller",
    "capture_hierarchies",
    "problem_set",
    # the swap records (chapter 8)
    "growth_fit",
    "load_swap",
    "write_swap",
    # profile and ablations (chapter 7)
    "profile_step",
    "split_ablation",
    "fast_path_ablation",
    # command line
    "add_parser",
    "run_command",
    "main",
]
