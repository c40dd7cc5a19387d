"""``bench authors``: hompc beside the authors' implementation, on the same initial states, in one session.

The authors' side runs in a subprocess with **their** interpreter and their checkout on
``PYTHONPATH``: our driver script :mod:`hompc.bench.authors_driver` (standard library, numpy
and their packages only) calls their scenario functions, records one run (the plant states
after every step and which level QPs had no solution; also the warm-up) and times one whole
run after it. The hompc side runs here, in this process, on the initial states their run
started from: one recorded run (also the warm-up), then timed runs of the scenario's ``run()``
with ``closed_loop_only=True`` (the controller built and the closed loop run; the KPIs the
scenario computes after the loop are left out, as the authors' functions compute none), for
each hompc formulation (``paper`` and ``authors``, :data:`~hompc.scenarios.base.FORMULATIONS`).

The two sides never run at the same time, and their timed runs alternate: for each of the
``repeats``, one driver process (a warm-up, then a timed run of theirs), then one timed run of
hompc per formulation. So the walls of a ratio are taken in pairs, seconds apart. This 2-core
machine's speed drifts by tens of percent within minutes (the same hompc run took 140 ms and
79 ms a few minutes apart); with every authors' run first and every hompc run after them, one
side of a ratio could fall in a slow phase and the other not.

One record per (case, formulation) with ``scenario``, ``variant``, ``formulation``,
``authors_wall_s`` and ``hompc_wall_s`` (medians of the timed runs, whole closed-loop runs
in process, no plotting; ``hompc_wall_covers`` and ``authors_wall_covers`` say what each
includes), ``ratio`` (authors / hompc), ``max_position_deviation_m`` (largest
distance between the two robots' positions at the same sample, over the run and the fleet),
``final_state_authors``, ``final_state_hompc``, the authors' failed level QPs, the initial
states, the machine and package versions of both sides, and ``source``, the hompc commit measured
(:func:`~hompc.bench.machine.source_revision`).

Their solver ends the cascade of a step at a level whose QP fails (see the reproduction
notes); hompc does not, and has no option for it. To show how much of a deviation that
explains, records of the ``authors`` formulation also carry ``replay``: the same hompc run
with, at each step where a level of theirs failed, that level and the ones below left out
for that step (:class:`ReplayCascadeEnds`, an event of this benchmark, not of the solver).

The trajectories (positions and headings at every sample) go to a compressed ``.npz``
(:func:`write_trajectories`): ``authors__CASE``, ``hompc_FORMULATION__CASE`` and
``hompc_authors_replayed__CASE``, each (T+1, n_r, ns).
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from hompc.bench.machine import _REVISION, THREAD_ENV, _now, machine_info, package_versions
from hompc.errors import HompcError
from hompc.sim import Event

__all__ = [
    "AUTHORS_CASES",
    "AuthorsBenchError",
    "ReplayCascadeEnds",
    "authors_command",
    "run_authors_driver",
    "check_authors_result",
    "hompc_run",
    "compare",
    "bench_authors",
    "write_trajectories",
    "DRIVER",
    "HOMPC_WALL_COVERS",
    "AUTHORS_WALL_COVERS",
]

#: The driver script executed by the authors' interpreter.
DRIVER = Path(__file__).with_name("authors_driver.py")

#: Authors' case (see ``authors_driver.CASES``) -> (label, hompc scenario, its options besides the formulation).
AUTHORS_CASES: dict[str, tuple[str, str, dict]] = {
    "a1-hierarchical": ("V-A1 prioritized", "conflicting-goals", {"method": "hierarchical"}),
    "a1-weighted-10": ("V-A1 weighted kappa=10", "conflicting-goals", {"method": "weighted", "kappa": 10.0}),
    "a1-weighted-100": ("V-A1 weighted kappa=100", "conflicting-goals", {"method": "weighted", "kappa": 100.0}),
    "a1-weighted-1000": ("V-A1 weighted kappa=1000", "conflicting-goals", {"method": "weighted", "kappa": 1000.0}),
    "a2-hierarchical": ("V-A2 prioritized", "multiple-tasks", {"method": "hierarchical"}),
    "a2-weighted-100": ("V-A2 weighted kappa=100", "multiple-tasks", {"method": "weighted", "kappa": 100.0}),
    "b1-6u-fixed": (
        "V-B1 coverage 6u, fixed 15 s switch",
        "coverage-charging",
        {"method": "hierarchical", "fleet": "6u", "switch": "fixed"},
    ),
    "b2-formation-first": (
        "V-B2 formation first",
        "formation-centroid",
        {"method": "hierarchical", "order": "formation-first"},
    ),
}

#: Sections of the paper, by hompc scenario.
_SECTION = {
    "conflicting-goals": "V-A1",
    "multiple-tasks": "V-A2",
    "coverage-charging": "V-B1",
    "formation-centroid": "V-B2",
}


class AuthorsBenchError(HompcError):
    """The authors' side could not be run, or its answer does not follow the driver's protocol."""


# -- the authors' side ------------------------------------------------------------------
def authors_command(python: str, request: Path, result: Path) -> list[str]:
    """The command that runs the driver with the authors' interpreter."""
    return [str(python), str(DRIVER), str(request), str(result)]


def run_authors_driver(
    python: str,
    pythonpath: str,
    cases: Sequence[str],
    repeats: int = 3,
    *,
    progress: Callable[[dict], None] | None = None,
    timeout_s: float | None = 3600.0,
) -> dict:
    """Run :mod:`~hompc.bench.authors_driver` with the authors' interpreter; return its checked result.

    Args:
        python: the authors' interpreter.
        pythonpath: ``PYTHONPATH`` for it (their checkout's packages).
        cases: driver case names (keys of :data:`AUTHORS_CASES`).
        repeats: timed runs per case (after the recorded one).
        progress: called with each progress line the driver prints.

    Raises:
        AuthorsBenchError: the interpreter is missing, the driver failed (its last
            standard-error lines are in the message) or its result is malformed.
    """
    if not Path(python).exists():
        raise AuthorsBenchError(f"the authors' interpreter {python!r} does not exist (pass --python)")
    env = dict(os.environ, **THREAD_ENV, PYTHONPATH=pythonpath, MPLBACKEND="Agg", PYTHONUNBUFFERED="1")
    with tempfile.TemporaryDirectory(prefix="hompc-authors-") as tmp:
        request, result = Path(tmp) / "request.json", Path(tmp) / "result.json"
        request.write_text(json.dumps({"cases": list(cases), "repeats": int(repeats), "quiet": True}))
        proc = subprocess.Popen(
            authors_command(python, request, result),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=tmp,
        )
        t0 = time.perf_counter()
        for line in proc.stdout:
            line = line.strip()
            if line.startswith("{") and progress is not None:
                progress(json.loads(line))
            if timeout_s is not None and time.perf_counter() - t0 > timeout_s:
                proc.kill()
                break
        stderr = proc.stderr.read()
        code = proc.wait()
        if code != 0 or not result.exists():
            tail = "\n".join(stderr.strip().splitlines()[-15:])
            raise AuthorsBenchError(f"the authors' driver exited with code {code}:\n{tail}")
        data = json.loads(result.read_text())
    return check_authors_result(data, cases, repeats)


def check_authors_result(data: dict, cases: Sequence[str], repeats: int) -> dict:
    """Check the driver's answer (the protocol of :mod:`~hompc.bench.authors_driver`); return it.

    Every requested case must be there once, with ``repeats`` walls, a trajectory of
    equal-length robot states starting at ``initial_states``, and failed level QPs as
    ``[step, priority]`` pairs.
    """
    if not isinstance(data, dict) or not isinstance(data.get("cases"), list):
        raise AuthorsBenchError("the authors' driver returned no list of cases")
    got = [c.get("case") for c in data["cases"]]
    if got != list(cases):
        raise AuthorsBenchError(f"the authors' driver returned cases {got}, asked for {list(cases)}")
    for c in data["cases"]:
        name = c["case"]
        for key in ("states", "initial_states", "walls_s", "failed_level_qps", "level_qps"):
            if key not in c:
                raise AuthorsBenchError(f"case {name!r}: the authors' driver returned no {key!r}")
        if len(c["walls_s"]) != repeats or not all(isinstance(w, (int, float)) and w > 0 for w in c["walls_s"]):
            raise AuthorsBenchError(f"case {name!r}: expected {repeats} positive walls, got {c['walls_s']}")
        S = np.asarray(c["states"], dtype=float)
        if S.ndim != 3 or S.shape[0] < 2 or not np.all(np.isfinite(S)):
            raise AuthorsBenchError(f"case {name!r}: states must be finite (T+1, robots, ns), got shape {S.shape}")
        if not np.array_equal(S[0], np.asarray(c["initial_states"], dtype=float)):
            raise AuthorsBenchError(f"case {name!r}: the trajectory does not start at the initial states")
        for item in c["failed_level_qps"]:
            if len(item) != 2 or not all(isinstance(v, int) for v in item):
                raise AuthorsBenchError(f"case {name!r}: failed level QPs must be [step, priority], got {item!r}")
    return data


# -- the hompc side -----------------------------------------------------------------------
#: Dynamics, input limits, rate limits: the first levels in both implementations.
_MODEL_LEVELS = 3


class ReplayCascadeEnds(Event):
    """Leave out, at given steps, a level and every level below it (the authors' failed levels, replayed).

    Their solver stops a step's cascade at the first level whose QP has no solution and
    applies the solution of the levels above. Solving only the levels above is the same
    thing, because lower levels never change a higher level's solution. ``failures`` maps
    a step index to the index of that level among all the solver's levels (dynamics = 0,
    as in their code); the levels are restored after the step. A benchmark device, not a
    solver option.
    """

    def __init__(self, failures: dict[int, int]) -> None:
        self.failures = {int(k): int(p) for k, p in failures.items()}

    def start(self, mpc, states, t0) -> None:
        self.step = 0
        self.saved = None
        self.replayed: list[tuple[int, int]] = []

    def before_step(self, t, states, mpc) -> list:
        p = self.failures.get(self.step)
        if p is None:
            return []
        n_model = len(mpc.all_levels) - len(mpc.levels)  # 0 when the levels hold the model tasks themselves
        if p < _MODEL_LEVELS:
            raise AuthorsBenchError(f"step {self.step}: cannot leave out level {p}, a model level")
        if p < len(mpc.all_levels):
            self.saved = mpc.levels
            mpc.levels = self.saved[: p - n_model]
            self.replayed.append((self.step, p))
        return []

    def after_step(self, t, dt, states, inputs, new_states, mpc) -> list:
        if self.saved is not None:
            mpc.levels, self.saved = self.saved, None
        self.step += 1
        return []


#: What the timed walls of each side include (stored in every record).
HOMPC_WALL_COVERS = (
    "the scenario's run() with closed_loop_only=True: parameters, controller, initial states, "
    "the closed loop (every MPC step, the plant, the events, the logged arrays); not the KPIs "
    "computed after the loop"
)
AUTHORS_WALL_COVERS = (
    "their scenario function as their scripts call it, visual_method='none': set-up, the closed "
    "loop with their per-step printing captured in memory, the closing solve-time printout"
)


def hompc_run(scenario: str, options: dict, formulation: str, initial=None, events=(), closed_loop_only=False):
    """One run of a hompc scenario (the module's ``run()``), from ``initial`` states if given."""
    from importlib import import_module

    module = {
        "conflicting-goals": "conflicting_goals",
        "multiple-tasks": "multiple_tasks",
        "coverage-charging": "coverage_charging",
        "formation-centroid": "formation_centroid",
    }[scenario]
    kwargs = dict(options, formulation=formulation, events=list(events), closed_loop_only=closed_loop_only)
    if initial is not None and scenario in ("coverage-charging", "formation-centroid"):
        kwargs["initial"] = initial
    return import_module(f"hompc.scenarios.{module}").run(**kwargs)


def _trajectory(result) -> np.ndarray:
    """(T+1, n_r, ns) of a hompc run (robots of one state size)."""
    return np.stack(result.sim.states, axis=1)


def compare(authors: np.ndarray, hompc: np.ndarray, dt: float) -> dict:
    """Position deviation between two trajectories (T+1, n_r, >= 2) sampled at the same times."""
    if authors.shape[:2] != hompc.shape[:2]:
        raise AuthorsBenchError(f"trajectories of shapes {authors.shape} and {hompc.shape} cannot be compared")
    dev = np.linalg.norm(authors[:, :, :2] - hompc[:, :, :2], axis=2)
    k, r = np.unravel_index(int(np.argmax(dev)), dev.shape)
    return {
        "max_position_deviation_m": float(dev.max()),
        "max_deviation_time_s": round(float(k * dt), 9),
        "max_deviation_robot": int(r),
        "final_position_deviation_m": float(dev[-1].max()),
        "mean_position_deviation_m": float(dev.mean()),
    }


def _time_to_goal(states: np.ndarray, dt: float) -> float:
    """V-A1: first time within 1 m of T_a on the sample times (the scenario's KPI)."""
    from hompc.scenarios.base import time_to_reach
    from hompc.scenarios.conflicting_goals import Parameters

    p = Parameters()
    d = np.linalg.norm(states[:, 0, :2] - np.asarray(p.goal_a), axis=1)
    return time_to_reach(np.arange(d.size) * dt, d, p.reach_radius_m)


def _plain(value):
    """Arguments as JSON can hold them: infinite weights as the string ``"inf"``."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return "inf" if value > 0 else "-inf"
    return value


def _printed_time_to_goal(printed: Sequence[str]) -> float | None:
    for line in printed:
        if "time to reach the goal" in line.lower():
            try:
                return float(line.split(":")[1].split()[0])
            except (IndexError, ValueError):
                return None
    return None


def bench_authors(
    python: str,
    pythonpath: str,
    *,
    cases: Sequence[str] | None = None,
    formulations: Sequence[str] = ("paper", "authors"),
    repeats: int = 3,
    replay: bool = True,
    progress: Callable[[str], None] | None = print,
    authors_result: dict | None = None,
) -> tuple[list[dict], dict[str, np.ndarray]]:
    """Run both implementations on the same starts; return the records and the trajectories.

    Args:
        python, pythonpath: the authors' interpreter and its ``PYTHONPATH``.
        cases: keys of :data:`AUTHORS_CASES` (default all).
        formulations: hompc formulations to run for each case.
        repeats: timed runs per side and case (after one recorded warm-up run).
        replay: also run the ``authors`` formulation with their failed levels replayed.
        progress: called with a line of text per finished piece (``None``: silent).
        authors_result: the driver's answer, if already at hand: the cases it holds run no
            subprocess (the others do, one per repeat, paired with hompc's timed runs).

    Returns:
        ``(records, trajectories)``; see the module docstring.
    """
    cases = list(AUTHORS_CASES) if cases is None else list(cases)
    unknown = [c for c in cases if c not in AUTHORS_CASES]
    if unknown:
        raise AuthorsBenchError(f"unknown case {unknown[0]!r}; known: {', '.join(AUTHORS_CASES)}")
    say = progress or (lambda text: None)
    load_start = machine_info()["load_average"]

    def authors_run(name: str, r: int) -> dict:
        """One driver process for case ``name``: their recorded warm-up and timed run ``r``."""

        def on_line(obj: dict) -> None:
            say(f"  authors {name}: run {r + 1}/{repeats} {obj.get('wall_s', 0):.2f} s")

        return run_authors_driver(python, pythonpath, [name], 1, progress=on_line)

    by_case = {} if authors_result is None else {c["case"]: c for c in authors_result["cases"]}
    trajectories: dict[str, np.ndarray] = {}
    records = []
    for name in cases:
        fresh = name not in by_case  # their runs of this case are still to come, paired with ours
        if fresh:
            result = authors_run(name, 0)
            by_case[name] = result["cases"][0]
            authors_result = authors_result or result
        a = by_case[name]
        label, scenario, options = AUTHORS_CASES[name]
        A = np.asarray(a["states"], dtype=float)
        trajectories[f"authors__{name}"] = A
        initial = [np.asarray(s, dtype=float) for s in a["initial_states"]]
        failures: dict[int, int] = {}
        for step, priority in a["failed_level_qps"]:
            failures.setdefault(step, priority)
        recordings = {f: hompc_run(scenario, options, f, initial) for f in formulations}  # also the warm-ups
        hompc_walls: dict[str, list[float]] = {f: [] for f in formulations}
        for r in range(repeats):
            if fresh and r:
                a["walls_s"] = [*a["walls_s"], authors_run(name, r)["cases"][0]["walls_s"][0]]
            for formulation in formulations:
                t0 = time.perf_counter()
                hompc_run(scenario, options, formulation, initial, closed_loop_only=True)
                hompc_walls[formulation].append(time.perf_counter() - t0)
        for formulation in formulations:
            recorded, walls = recordings[formulation], hompc_walls[formulation]
            H = _trajectory(recorded)
            dt = recorded.sim.dt
            trajectories[f"hompc_{formulation}__{name}"] = H
            authors_wall = float(np.median(a["walls_s"])) if a["walls_s"] else None
            hompc_wall = float(np.median(walls)) if walls else None
            rec = {
                "scenario": _SECTION[scenario],
                "variant": label,
                "formulation": formulation,
                "authors_case": name,
                "authors_function": a.get("function"),
                "authors_arguments": _plain(a.get("arguments")),
                "hompc_scenario": scenario,
                "hompc_options": recorded.options,
                "authors_wall_s": authors_wall,
                "hompc_wall_s": hompc_wall,
                "ratio": authors_wall / hompc_wall if authors_wall and hompc_wall else None,
                "hompc_wall_covers": HOMPC_WALL_COVERS,
                "authors_wall_covers": AUTHORS_WALL_COVERS,
                "authors_walls_s": list(a["walls_s"]),
                "hompc_walls_s": walls,
                "authors_recording_wall_s": a.get("warmup_wall_s"),
                "repeats": repeats,
                "steps": int(A.shape[0] - 1),
                "dt_s": dt,
                **compare(A, H, dt),
                "final_state_authors": A[-1].tolist(),
                "final_state_hompc": H[-1].tolist(),
                "initial_states": A[0].tolist(),
                "authors_level_qps": a["level_qps"],
                "authors_failed_level_qps": len(a["failed_level_qps"]),
                "authors_cascade_ends": {str(k): p for k, p in sorted(failures.items())},
                "authors_printed": a.get("printed", []),
            }
            if scenario == "conflicting-goals":
                rec["time_to_goal_authors_s"] = _time_to_goal(A, dt)
                rec["time_to_goal_authors_printed_s"] = _printed_time_to_goal(a.get("printed", []))
                rec["time_to_goal_hompc_s"] = recorded.kpis["time_to_goal_s"]
            if formulation == "authors" and replay and failures:
                event = ReplayCascadeEnds(failures)
                replayed = hompc_run(scenario, options, formulation, initial, events=[event])
                R = _trajectory(replayed)
                trajectories[f"hompc_authors_replayed__{name}"] = R
                rec["replay"] = {
                    **compare(A, R, dt),
                    "final_state_hompc": R[-1].tolist(),
                    "replayed_steps": len(event.replayed),
                }
            records.append(rec)
            say(
                f"{label:38s} {formulation:8s} authors {authors_wall or 0:7.3f} s  hompc {hompc_wall or 0:6.3f} s  "
                f"ratio {rec['ratio'] or 0:5.1f}  max deviation {rec['max_position_deviation_m']:.3g} m"
            )
    meta = {
        "machine": machine_info(),
        "load_average_at_start": load_start,
        "versions": package_versions(),
        "authors_versions": {**authors_result.get("versions", {}), "python": authors_result.get("python")},
        "source": _REVISION,
        "measured_at": _now(),
    }
    for rec in records:
        rec.update(meta)
    return records, trajectories


def write_trajectories(trajectories: dict[str, np.ndarray], path: str | Path) -> Path:
    """Write the trajectories of :func:`bench_authors` to a compressed ``.npz``."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, **{k: np.asarray(v, dtype=float) for k, v in trajectories.items()})
    return out
