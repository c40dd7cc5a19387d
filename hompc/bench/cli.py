"""The command line: ``python -m hompc bench table2|rtf|solvers|authors`` and ``python -m hompc.bench``,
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
from hompc.bench.table2 import _table2_child, bench_table2
from hompc.bench.tables import format_authors, format_rtf, format_solvers, format_table2


def _child(case: dict) -> list[dict]:
    kind = case["kind"]
    if kind == "table2":
        return [_table2_child(case)]
    if kind == "rtf":
        return [_rtf_child(case)]
    if kind == "solvers":
        return _solvers_child(case)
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
    """Give the parser of ``bench`` its sub-commands ``table2``, ``rtf``, ``solvers`` and ``authors``."""
    bsub = p.add_subparsers(dest="bench", required=True)

    def common(q) -> None:
        q.add_argument("--json", metavar="OUT", help="write the records to this JSON file")
        q.add_argument("--workers", type=int, help="parallel cases (default: number of cores)")
        q.add_argument("--scheduler", metavar="ADDRESS", help="run the cases on this Dask scheduler")

    q = bsub.add_parser("table2", help="Table II: whole runs, hierarchical and weighted")
    q.add_argument("--repeats", type=int, default=3)
    common(q)
    q = bsub.add_parser("rtf", help="Fig. 7: real-time factor over fleet size and horizon")
    q.add_argument("--robots", type=int, nargs="+", default=list(RTF_ROBOTS))
    q.add_argument("--horizons", type=int, nargs="+", default=list(RTF_HORIZONS))
    q.add_argument("--steps", type=int, default=10, help="timed MPC steps per cell")
    q.add_argument("--warmup", type=int, default=1, help="untimed MPC steps first")
    q.add_argument("--budget", type=float, default=60.0, help="seconds per cell before it is stopped")
    q.add_argument("--backend", default="quadprog")
    common(q)
    q = bsub.add_parser("solvers", help="every QP backend on the same problems: speed and per-level accuracy")
    q.add_argument("--cases", type=int, default=100, help="random hierarchies")
    default_sets = " ".join(repr(s) for s in ("random", "examples", *MPC_SETS))
    q.add_argument("--sets", nargs="+", help=f"problem sets (default: {default_sets})")
    q.add_argument("--repeats", type=int, default=3)
    common(q)
    q = bsub.add_parser(
        "authors", help="hompc beside the authors' implementation: same starts, one session (needs their checkout)"
    )
    q.add_argument("--python", required=True, metavar="AUTHORS_PYTHON", help="the authors' interpreter")
    q.add_argument("--pythonpath", required=True, metavar="AUTHORS_PYTHONPATH", help="PYTHONPATH of their packages")
    q.add_argument("--repeats", type=int, default=3, help="timed runs per side and case, after a warm-up")
    q.add_argument("--cases", nargs="+", help="authors' cases (default all: a1-*, a2-*, b1-6u-fixed, b2-...)")
    q.add_argument("--json", metavar="OUT", help="write the records to this JSON file")
    q.add_argument("--npz", metavar="OUT", help="trajectories (default: beside --json, *_trajectories.npz)")
    p.set_defaults(func=run_command)


def add_parser(sub) -> None:
    """Add the ``bench`` command (with ``table2``, ``rtf``, ``solvers``, ``authors``) to an argparse sub-parser set."""
    _add_commands(sub.add_parser("bench", help="benchmarks of Section VI: table2, rtf (Fig. 7), solvers, authors"))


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
    elif args.bench == "rtf":
        records = bench_rtf(
            robots=args.robots,
            horizons=args.horizons,
            steps=args.steps,
            warmup=args.warmup,
            budget_s=args.budget,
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
