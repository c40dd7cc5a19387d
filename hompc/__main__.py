"""Command line: ``python -m hompc COMMAND``.

Commands:
    list       the scenarios of Section V and their options
    run        run one scenario, print its KPIs, write DIR/result.json and DIR/trajectory.npz
    figures    regenerate every figure and table into a folder (``--out DIR``)
    check      solve random hierarchies with every backend and the reference; print the worst gaps
    bench      benchmarks of Section VI: ``bench table2``, ``bench rtf`` (Fig. 7), ``bench solvers``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _cmd_check(args) -> int:
    import warnings

    from hompc.check import check_random_hierarchies

    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
    res = check_random_hierarchies(cases=args.cases, seed=args.seed)
    print(f"random hierarchies: {res.cases} cases, {res.levels} levels, {res.seconds:.1f} s")
    print(f"  worst per-level gap quadprog vs cvxpy (relative):            {res.worst_backends:.3g}")
    print(f"  worst per-level gap vs explicit lexicographic reference:     {res.worst_reference:.3g}")
    print(f"  cases left out of the reference comparison (sigma-sensitive): {res.sigma_sensitive}")
    print(f"  worst worsening of a higher level by lower ones (relative):  {res.worst_drift:.3g}")
    return 0


def _cmd_list(args) -> int:
    from hompc import scenarios

    scenarios._load()
    for sc in sorted(scenarios.SCENARIOS.values(), key=lambda s: s.section):
        opts = ", ".join(
            f"--{o.name} {'|'.join(map(str, o.choices)) if o.choices else o.kind.__name__} (default {o.default})"
            for o in sc.options
        )
        print(f"{sc.name:20s} {sc.section:6s} {sc.summary}")
        print(f"{'':27s}options: {opts}")
    return 0


def _cmd_run(args) -> int:
    from hompc import scenarios
    from hompc.errors import HompcError

    given = {
        "method": args.method,
        "kappa": args.kappa,
        "fleet": args.fleet,
        "order": args.order,
        "switch": args.switch,
        "formulation": args.formulation,
        "robots": args.robots,
        "seed": args.seed,
        "goal_order": args.goal_order,
    }
    try:
        result = scenarios.run(args.scenario, **given)
    except HompcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(result.summary())
    for path in result.save(args.out):
        print(f"wrote {path}")
    return 0


def _cmd_figures(args) -> int:
    from hompc.figures import make_all

    out = Path(args.out)
    for path in make_all(out, only=args.only):
        print(path)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hompc", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the scenarios").set_defaults(func=_cmd_list)
    p = sub.add_parser("run", help="run one scenario")
    p.add_argument("scenario")
    p.add_argument("--method", choices=["hierarchical", "weighted"])
    p.add_argument("--kappa", type=float)
    p.add_argument("--fleet")
    p.add_argument("--order")
    p.add_argument("--switch", help="coverage-charging: battery (default) or fixed (15 s)")
    p.add_argument("--formulation", help="paper (default: the equations as printed) or authors (as the authors' code)")
    p.add_argument("--robots", type=int, help="circle-swap: number of robots (default 20)")
    p.add_argument("--seed", type=int, help="circle-swap: seed of the start jitter (default 0)")
    p.add_argument("--goal-order", help="circle-swap: auto (default), robot-ordered or shared goal levels")
    p.add_argument("--out", default="results")
    p.set_defaults(func=_cmd_run)
    p = sub.add_parser("check", help="cross-check the backends and the reference on random hierarchies")
    p.add_argument("--cases", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_cmd_check)
    p = sub.add_parser("figures", help="regenerate every figure and table")
    p.add_argument("--out", default="figures")
    p.add_argument("--only", nargs="+", help="only these figure groups (e.g. hqp conflicting-goals)")
    p.set_defaults(func=_cmd_figures)
    from hompc.bench import add_parser as add_bench_parser

    add_bench_parser(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
