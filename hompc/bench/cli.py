"""The command line: ``python -m hompc bench table2|rtf|solvers|dense|authors|versus`` and ``python -m hompc.bench``,
including the internal ``_case JSON`` entry that a fresh process of :func:`~hompc.bench.runner.run_case` runs."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from hompc.bench.problems import MPC_SETS
from hompc.bench.rtf import RTF_HORIZONS, RTF_ROBOTS, _rtf_child, bench_rtf
from hompc.bench.runner import _emit
from hompc.bench.solvers import _solvers_child, bench_solvers
from hompc.bench.swap import SWAP_BUDGET_S, SWAP_FLEETS, SWAP_METHODS, SWAP_ROBOTS, _swap_child
from hompc.bench.table2 import _table2_child, bench_table2
from hompc.bench.tables import format_authors, format_rtf, format_solvers, format_swap, format_table2

#: The scenarios of ``bench rtf``: Fig. 7's coverage fleet (the default) and the coupled swap.
RTF_SCENARIOS = ("coverage", "circle-swap")
#: Defaults of ``bench rtf`` per scenario (``None`` on the command line: take these).
_RTF_DEFAULTS = {
    "coverage": {"robots": list(RTF_ROBOTS), "horizons": list(RTF_HORIZONS), "budget": 60.0, "steps": 10, "warmup": 1},
    "circle-swap": {"robots": list(SWAP_ROBOTS), "horizons": [4], "budget": SWAP_BUDGET_S},
}


def _child(case: dict) -> list[dict]:
    kind = case["kind"]
    if kind == "table2":
        return [_table2_child(case)]
    if kind == "rtf":
        return [_rtf_child(case)]
    if kind == "swap":
        return [_swap_child(case)]
    if kind == "solvers":
        return _solvers_child(case)
    if kind == "dense":
        from hompc.bench.dense import _dense_child

        return [_dense_child(case)]
    raise ValueError(f"unknown benchmark case kind {kind!r}")


def _write_json(records, path: str | None) -> None:
    if not path:
        return
    from hompc.scenarios.base import jsonable

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(jsonable(list(records)), indent=1) + "\n")
    print(f"wrote {out}")


def _add_commands(p: argparse.ArgumentParser) -> None:
    """Give the parser of ``bench`` its sub-commands (table2, rtf, solvers, dense, authors, versus)."""
    bsub = p.add_subparsers(dest="bench", required=True)

    def common(q) -> None:
        q.add_argument("--json", metavar="OUT", help="write the records to this JSON file")
        q.add_argument("--workers", type=int, help="parallel cases (default: number of cores)")
        q.add_argument("--scheduler", metavar="ADDRESS", help="run the cases on this Dask scheduler")

    q = bsub.add_parser("table2", help="Table II: whole runs, hierarchical and weighted")
    q.add_argument("--repeats", type=int, default=3)
    common(q)
    q = bsub.add_parser(
        "rtf", help="Fig. 7: real-time factor over fleet size and horizon; --scenario circle-swap: coupled fleets"
    )
    q.add_argument(
        "--scenario",
        choices=RTF_SCENARIOS,
        default="coverage",
        help="coverage (Fig. 7, default: a few steps per cell) or circle-swap (beyond the paper: whole runs)",
    )
    q.add_argument(
        "--robots", type=int, nargs="+", help=f"fleet sizes (default {RTF_ROBOTS}; circle-swap {SWAP_ROBOTS})"
    )
    q.add_argument("--horizons", type=int, nargs="+", help=f"n_c (default {RTF_HORIZONS}; circle-swap 4)")
    q.add_argument("--steps", type=int, help="coverage: timed MPC steps per cell (default 10)")
    q.add_argument("--warmup", type=int, help="coverage: untimed MPC steps first (default 1)")
    q.add_argument(
        "--budget",
        type=float,
        help=f"seconds per cell (case) before it is stopped (default 60; circle-swap {SWAP_BUDGET_S:g})",
    )
    q.add_argument("--backend", default="quadprog", help="coverage: QP backend")
    q.add_argument("--fleet", nargs="+", choices=SWAP_FLEETS, help="circle-swap: fleets (default omni)")
    q.add_argument("--methods", nargs="+", choices=SWAP_METHODS, help="circle-swap: methods (default both)")
    q.add_argument("--seeds", type=int, nargs="+", help="circle-swap: jitter seeds (default 0)")
    q.add_argument("--duration", type=float, help="circle-swap: simulated seconds (default: the scenario's 2R/2 + 10)")
    q.add_argument(
        "--merge", action="store_true", help="circle-swap: merge into the --json file, replacing the same cases"
    )
    q.add_argument(
        "--skip-done",
        action="store_true",
        help="circle-swap, with --merge: leave out the cases the --json file already has as complete runs",
    )
    q.add_argument(
        "--retry-slower",
        type=float,
        default=None,
        metavar="F",
        help="circle-swap: run a case again (twice at most) when the host ran a fixed reference workload more than "
        "F times slower around it than around the sweep's fastest case; the run with the fastest reference is kept",
    )
    common(q)
    q = bsub.add_parser("solvers", help="every QP backend on the same problems: speed and per-level accuracy")
    q.add_argument("--cases", type=int, default=100, help="random hierarchies")
    default_sets = " ".join(repr(s) for s in ("random", "examples", *MPC_SETS))
    q.add_argument("--sets", nargs="+", help=f"problem sets (default: {default_sets})")
    q.add_argument("--repeats", type=int, default=3)
    common(q)
    q = bsub.add_parser("dense", help="the default backend's dense QPs of whole runs: DAQP beside quadprog")
    q.add_argument("--cases", nargs="+", help="case labels (default all: V-A1, V-B1, V-B2, 'swap mixed 20', ...)")
    q.add_argument("--repeats", type=int, default=3, help="timed solves per QP and solver, the best kept")
    q.add_argument("--json", metavar="OUT", help="write the records to this JSON file")
    q = bsub.add_parser(
        "authors", help="hompc beside the authors' implementation: same starts, one session (needs their checkout)"
    )
    q.add_argument("--python", required=True, metavar="AUTHORS_PYTHON", help="the authors' interpreter")
    q.add_argument("--pythonpath", required=True, metavar="AUTHORS_PYTHONPATH", help="PYTHONPATH of their packages")
    q.add_argument("--repeats", type=int, default=3, help="timed runs per side and case, after a warm-up")
    q.add_argument("--cases", nargs="+", help="authors' cases (default all: a1-*, a2-*, b1-6u-fixed, b2-...)")
    q.add_argument("--json", metavar="OUT", help="write the records to this JSON file")
    q.add_argument("--npz", metavar="OUT", help="trajectories (default: beside --json, *_trajectories.npz)")
    q = bsub.add_parser(
        "versus", help="circle swap: this checkout beside another commit, both at once (CPU ms per MPC step)"
    )
    q.add_argument("--against", required=True, metavar="REV", help="the git revision to compare with (e.g. HEAD~3)")
    q.add_argument("--robots", type=int, nargs="+", default=[20, 40], help="fleet sizes (default 20 40)")
    q.add_argument("--fleet", choices=SWAP_FLEETS, nargs="+", default=["omni"], help="fleets (default omni)")
    q.add_argument("--steps", type=int, default=0, help="MPC steps per run (default 0: the whole run)")
    q.add_argument("--repeats", type=int, default=1, help="runs per case, the sides swapping cores (default 1)")
    q.add_argument("--json", metavar="OUT", help="write the records to this JSON file")
    p.set_defaults(func=run_command)


def add_parser(sub) -> None:
    """Add the ``bench`` command (table2, rtf, solvers, authors, versus) to an argparse sub-parser set."""
    help_text = "benchmarks of Section VI: table2, rtf (Fig. 7), solvers, authors; versus (another commit)"
    _add_commands(sub.add_parser("bench", help=help_text))


def run_command(args) -> int:
    """Run ``python -m hompc bench ...`` from parsed arguments."""
    t0 = time.perf_counter()
    if args.bench == "table2":
        records = bench_table2(repeats=args.repeats, workers=args.workers, scheduler=args.scheduler)
        text = format_table2(records)
    elif args.bench == "authors":
        from hompc.bench.authors import bench_authors, write_trajectories

        records, trajectories = bench_authors(args.python, args.pythonpath, cases=args.cases, repeats=args.repeats)
        text = format_authors(records)
        npz = args.npz or (
            str(Path(args.json).with_name(Path(args.json).stem + "_trajectories.npz")) if args.json else None
        )
        if npz:
            print(f"wrote {write_trajectories(trajectories, npz)}")
    elif args.bench == "dense":
        from hompc.bench.dense import bench_dense, format_dense

        try:
            records = bench_dense(args.cases, repeats=args.repeats)
        except ValueError as err:
            raise SystemExit(f"bench dense: {err}") from None
        text = format_dense(records)
    elif args.bench == "versus":
        from hompc.bench.versus import bench_versus, format_versus
        from hompc.errors import HompcError

        try:
            cases = [(n, f) for f in args.fleet for n in _robots(args.robots)]
            records = bench_versus(args.against, cases, args.steps, args.repeats)
        except HompcError as err:
            raise SystemExit(str(err)) from None
        text = format_versus(records)
    elif args.bench == "rtf" and args.scenario == "circle-swap":
        return _run_swap(args, t0)
    elif args.bench == "rtf":
        _only_for(
            args,
            "coverage",
            fleet="--fleet",
            methods="--methods",
            seeds="--seeds",
            duration="--duration",
            retry_slower="--retry-slower",
        )
        if args.merge or args.skip_done:
            raise SystemExit("bench rtf: --merge and --skip-done apply to --scenario circle-swap only")
        defaults = _RTF_DEFAULTS["coverage"]
        records = bench_rtf(
            robots=_robots(args.robots or defaults["robots"]),
            horizons=args.horizons or defaults["horizons"],
            steps=defaults["steps"] if args.steps is None else args.steps,
            warmup=defaults["warmup"] if args.warmup is None else args.warmup,
            budget_s=defaults["budget"] if args.budget is None else args.budget,
            workers=args.workers,
            scheduler=args.scheduler,
            backend=args.backend,
        )
        text = format_rtf(records)
    else:
        records = bench_solvers(
            cases=args.cases, sets=args.sets, repeats=args.repeats, workers=args.workers, scheduler=args.scheduler
        )
        text = format_solvers(records)
    print(text)
    print(f"bench {args.bench}: {time.perf_counter() - t0:.1f} s")
    _write_json(records, args.json)
    return 0


def _only_for(args, scenario: str, **options: str) -> None:
    """Stop with a clear message if an option of the other scenario was given."""
    given = [flag for name, flag in options.items() if getattr(args, name) is not None]
    if given:
        other = next(s for s in RTF_SCENARIOS if s != scenario)
        raise SystemExit(f"bench rtf: {', '.join(given)} applies to --scenario {other} only, not {scenario}")


def _robots(robots) -> list[int]:
    bad = [n for n in robots if n < 1]
    if bad:
        raise SystemExit(f"bench rtf: --robots must be integers >= 1, got {bad[0]}")
    return list(robots)


def _run_swap(args, t0: float) -> int:
    """``bench rtf --scenario circle-swap``: whole runs, the JSON document and its side ``.npz``."""
    from hompc.bench.swap import bench_swap, growth_fits, load_swap, merge_swap, target_rows, write_swap

    _only_for(args, "circle-swap", steps="--steps", warmup="--warmup")
    if args.merge and not args.json:
        raise SystemExit("bench rtf: --merge needs --json OUT (the file to merge into)")
    if args.skip_done and not args.merge:
        raise SystemExit("bench rtf: --skip-done needs --merge (and --json OUT)")
    if args.retry_slower is not None and not args.retry_slower >= 1.0:
        raise SystemExit(
            f"bench rtf: --retry-slower must be at least 1 (a factor over the fastest case), got {args.retry_slower}"
        )
    old = load_swap(args.json) if args.merge and Path(args.json).exists() else ({"records": []}, {})
    skip = [r["case_id"] for r in old[0]["records"] if r.get("complete")] if args.skip_done else []
    for case_id in skip:
        print(f"skipped {case_id}: already recorded")
    new_records: dict[str, dict] = {}
    new_steps: dict = {}

    def save(record: dict, arrays: dict) -> None:
        # every finished case is written at once: a stopped sweep keeps what it measured
        new_records[record["case_id"]] = record
        new_steps[record["case_id"]] = arrays
        if args.json:
            write_swap(args.json, *merge_swap(old, list(new_records.values()), new_steps))

    defaults = _RTF_DEFAULTS["circle-swap"]
    (horizon, *more) = args.horizons or defaults["horizons"]
    if more:
        raise SystemExit("bench rtf --scenario circle-swap: give one horizon (the scenario's n_c is 4)")
    records, steps = bench_swap(
        robots=_robots(args.robots or defaults["robots"]),
        fleets=args.fleet or ["omni"],
        methods=args.methods or list(SWAP_METHODS),
        seeds=args.seeds or [0],
        horizon=horizon,
        duration_s=args.duration,
        budget_s=defaults["budget"] if args.budget is None else args.budget,
        workers=args.workers,
        scheduler=args.scheduler,
        skip=skip,
        on_record=save,
        retry_slower=args.retry_slower,
    )
    merged, merged_steps = merge_swap(old, records, steps)
    print(format_swap(records, growth_fits(merged), target_rows(merged)))
    print(f"bench rtf --scenario circle-swap: {time.perf_counter() - t0:.1f} s")
    if args.json:
        for path in write_swap(args.json, merged, merged_steps):
            print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m hompc.bench _case JSON`` runs one case (internal); anything else is ``hompc bench``."""
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "_case":
        _emit({"result": _child(json.loads(argv[1]))})
        return 0
    parser = argparse.ArgumentParser(prog="python -m hompc bench")
    _add_commands(parser)
    args = parser.parse_args(argv)
    return args.func(args)
