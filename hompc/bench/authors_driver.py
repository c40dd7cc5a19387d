"""Driver of ``bench authors`` on the authors' side: run their scenarios, record, time, report as JSON.

This file is executed by the **authors' interpreter** in a subprocess, as a script::

    AUTHORS_PYTHON authors_driver.py REQUEST.json RESULT.json

with ``PYTHONPATH`` set to their checkout (the packages ``hierarchical_optimization_mpc``
and ``hierarchical_qp``). It imports only the standard library, numpy and their packages,
never ``hompc`` (their environment has other package versions). It calls their scenario
functions as their own scripts do; none of their code is copied here. To see their
trajectories it wraps, for the recording run only, the plant step ``evolve`` of the
scenario module (states after every step) and ``HierarchicalQP._solve_qp`` (which
level QPs returned no solution); the timed runs use their code untouched.

Request (JSON): ``{"cases": [NAME, ...], "repeats": 3, "quiet": true}``, names from
:data:`CASES`. Result (JSON): ``{"versions": {...}, "python": ..., "cases": [{...}]}``,
one entry per case with ``initial_states`` (robot, state), ``states`` (T+1, robot,
state; row 0 the initial state), ``walls_s`` (one per timed repeat), ``warmup_wall_s``,
``failed_level_qps`` (``[step, priority]`` of every level QP without a solution),
``level_qps`` (their count), ``printed`` (their closing lines, e.g. their
time-to-goal) and ``arguments`` (how their function was called). Progress goes to
standard output as JSON lines ``{"progress": NAME, ...}``.

With ``quiet`` every timed run has standard output and error redirected to an in-memory
buffer: their scripts print the state and the input at every step, which is part of
their run as published (the recording run is captured the same way).
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import platform
import sys
import time

import numpy as np

#: Case name -> (scenario, variant, module, function, keyword arguments); weights as their ``main()`` uses them.
#: A hard weight must be the object ``numpy.inf``: their weighted solver tests ``weight is np.inf``.
CASES = {
    "a1-hierarchical": ("V-A1", "hierarchical", "toy_problem_1", "exp", {"hierarchical": True}),
    "a1-weighted-10": (
        "V-A1",
        "weighted kappa=10",
        "toy_problem_1",
        "exp",
        {"hierarchical": False, "weights": [np.inf, np.inf, 1.0, 0.1, 0.1]},
    ),
    "a1-weighted-100": (
        "V-A1",
        "weighted kappa=100",
        "toy_problem_1",
        "exp",
        {"hierarchical": False, "weights": [100.0, 100.0, 1.0, 0.01, 0.01]},
    ),
    "a1-weighted-1000": (
        "V-A1",
        "weighted kappa=1000",
        "toy_problem_1",
        "exp",
        {"hierarchical": False, "weights": [100.0, 100.0, 1.0, 0.001, 0.001]},
    ),
    "a2-hierarchical": ("V-A2", "hierarchical", "toy_problem_2", "exp", {"hierarchical": True}),
    "a2-weighted-100": (
        "V-A2",
        "weighted kappa=100",
        "toy_problem_2",
        "exp",
        {"hierarchical": False, "weights": [100.0, 100.0] + [0.01**i for i in range(6)]},
    ),
    "b1-6u-fixed": ("V-B1", "6u, fixed switch at 15 s", "example_multi_robot", "main_coverage", {"n_robots": [6, 0]}),
    "b2-formation-first": (
        "V-B2",
        "formation first",
        "example_multi_robot",
        "main_formation",
        {"n_robots": [0, 5]},
    ),
}

#: The single robot of the toy problems starts at the origin (their ``main()``).
_TOY_START = [[[0.0, 0.0, 0.0]], []]


def _call(module, function: str, kwargs: dict):
    """Call their scenario function the way their scripts do (quadprog, no plotting)."""
    fn = getattr(module, function)
    args = dict(kwargs, solver="quadprog", visual_method="none")
    if function == "exp":
        return fn([[np.array(s) for s in c] for c in _TOY_START], **args)
    return fn(hierarchical=args.pop("hierarchical", True), **args)


def _flat(states) -> list[list[float]]:
    """Their per-class lists of robot states -> one list per robot (unicycles, then omnidirectional)."""
    return [np.asarray(s, dtype=float).reshape(-1).tolist() for c in states for s in c]


def _record(module, function: str, kwargs: dict) -> dict:
    """One run with the plant step and the level QPs observed; returns the trajectory and the failures."""
    import hierarchical_qp.hierarchical_qp as hq

    states: list = []
    initial: list = []
    failed: list = []
    count = {"qps": 0}
    original_evolve = module.evolve
    original_solve = hq.HierarchicalQP._solve_qp

    def evolve(s, u_star, dt):
        if not states:
            initial.append(_flat(s))
        out = original_evolve(s, u_star, dt)
        states.append(_flat(out))
        return out

    def solve_qp(self, *args, **kwargs):
        sol = original_solve(self, *args, **kwargs)
        count["qps"] += 1
        if sol is None:
            priority = kwargs.get("priority", args[-1] if args else None)
            failed.append([len(states), int(priority) if priority is not None else None])
        return sol

    module.evolve = evolve
    hq.HierarchicalQP._solve_qp = solve_qp
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
            t0 = time.perf_counter()
            _call(module, function, kwargs)
            wall = time.perf_counter() - t0
    finally:
        module.evolve = original_evolve
        hq.HierarchicalQP._solve_qp = original_solve
    printed = [line for line in out.getvalue().splitlines() if "goal" in line.lower() or "elapsed" in line.lower()]
    return {
        "initial_states": initial[0],
        "states": [initial[0], *states],
        "failed_level_qps": failed,
        "level_qps": count["qps"],
        "printed": printed[-3:],
        "warmup_wall_s": wall,
    }


def _timed(module, function: str, kwargs: dict, quiet: bool) -> float:
    """Wall time of one whole run of their function, untouched."""
    sink = io.StringIO()
    with contextlib.ExitStack() as stack:
        if quiet:
            stack.enter_context(contextlib.redirect_stdout(sink))
            stack.enter_context(contextlib.redirect_stderr(io.StringIO()))
        t0 = time.perf_counter()
        _call(module, function, kwargs)
        return time.perf_counter() - t0


def _versions() -> dict:
    from importlib import metadata

    out = {}
    for name in ("numpy", "scipy", "casadi", "quadprog", "qpsolvers"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def run(request: dict, progress=None) -> dict:
    """Run the requested cases; ``progress(obj)`` receives one dict per finished run."""
    import importlib

    repeats = int(request.get("repeats", 3))
    quiet = bool(request.get("quiet", True))
    results = []
    for name in request["cases"]:
        if name not in CASES:
            raise SystemExit(f"unknown case {name!r}; known: {', '.join(CASES)}")
        scenario, variant, module_name, function, kwargs = CASES[name]
        module = importlib.import_module(f"hierarchical_optimization_mpc.{module_name}")
        entry = {"case": name, "scenario": scenario, "variant": variant, "function": f"{module_name}.{function}"}
        entry["arguments"] = copy.deepcopy(kwargs)
        entry.update(_record(module, function, kwargs))  # also the warm-up of the timed runs
        walls = []
        for r in range(repeats):
            walls.append(_timed(module, function, kwargs, quiet))
            if progress:
                progress({"progress": name, "repeat": r, "wall_s": walls[-1]})
        entry["walls_s"] = walls
        results.append(entry)
    return {"versions": _versions(), "python": platform.python_version(), "cases": results}


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: authors_driver.py REQUEST.json RESULT.json", file=sys.stderr)
        return 2
    with open(argv[0]) as f:
        request = json.load(f)
    stdout = sys.stdout

    def progress(obj) -> None:
        print(json.dumps(obj), file=stdout, flush=True)

    result = run(request, progress)
    with open(argv[1], "w") as f:
        json.dump(result, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
