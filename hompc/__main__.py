"""Command line: ``python -m hompc COMMAND``.

Commands:
    check      solve random hierarchies with every backend and the reference; print the worst gaps
    figures    regenerate the figures and tables into a folder (``--out DIR``)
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


def _cmd_figures(args) -> int:
    from hompc.figures import make_all

    out = Path(args.out)
    for path in make_all(out):
        print(path)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hompc", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("check", help="cross-check the backends and the reference on random hierarchies")
    p.add_argument("--cases", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_cmd_check)
    p = sub.add_parser("figures", help="regenerate every figure and table")
    p.add_argument("--out", default="figures")
    p.set_defaults(func=_cmd_figures)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
