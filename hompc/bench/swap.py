"""``bench rtf --scenario circle-swap``: whole circle-swap runs (beyond the paper), one fresh process per case.

A case is one closed-loop run of :mod:`hompc.scenarios.circle_swap`: ``(n_r, fleet, method,
seed)``, at the scenario's ``n_c = 4`` and ``dt = 0.05`` s unless overridden. The child
(:func:`_swap_child`) runs the scenario's own controller (:func:`~hompc.scenarios.circle_swap.build`)
through :func:`hompc.sim.simulate` with one extra event, :class:`StepRecorder`, which reads
after every step what the step left behind and prints it as one progress line:

* ``step_s``: :attr:`hompc.mpc.StepResult.step_time`, measured state to applied input;
* ``rows_kept`` and ``rows_all``: the collision rows that the reach bound of
  :class:`~hompc.tasks.CollisionAvoidance` kept, and the rows of all pairs (the sum of
  ``last_rows`` over the swap's collision tasks);
* ``centre_fraction``: the share of robots whose measured position (the state the step
  started from) lies within ``R / 2`` of the circle's centre;
* ``min_distance_m``: the smallest pair distance of the plant after the step;
* ``cpu_share``: the CPU time the child got over the step (and the plant step) per second of
  wall time, about 1 on a free core: a share well below 1 means other work on the machine took
  the core, and that step's time is inflated;
* ``priority_ok``: whether :meth:`~hompc.HierarchicalSolution.check_priority` passed
  (``None`` for the weighted baseline, which has no priorities to check). It is called after
  the step's timer stopped, so it costs wall time but not step time.

Before and after the run the child times :func:`hompc.bench.machine.host_reference`, a fixed
workload of numpy, scipy and DAQP calls, none of hompc's. The record's ``host_reference_ms`` is
the slower of the two: how fast the host ran around the case. On a shared machine that speed
drifts between sessions, and within a sweep it changes from one second to the next (36 to 70 ms
for the same workload in one sweep; 61, 61 and 37 ms in three samples in a row), and a case's
step times drift with it. Two samples of 0.2 s each can flag a host that was slow around a case,
not every slow second during it. ``retry_slower`` (``--retry-slower F``) makes a sweep run again,
up to ``retries`` times, each case whose reference is more than ``F`` times the lowest of the
sweep, and keep of its runs the one with the lowest reference. The choice reads the reference
only, never the step times; the record keeps the number of runs and the discarded references.

The parent (:func:`bench_swap`) builds the record from those lines, so a case stopped by its
budget still reports the percentiles of the steps it finished (its status says so).

**The crowded phase** (:data:`CROWDED_DEFINITION`): the steps whose measured state has at least
half of the robots within ``R / 2`` of the centre. The starts are on the circle of radius ``R``
and the goals too, so the first and last steps are never crowded; every path crosses the
centre, so the crowd forms there. It is a property of the measured states only, the same for
both methods and for every solver.

Growth (:func:`growth_fit`): the least-squares slope of ``log(crowded median step time)``
against ``log N`` over the finished cases of one fleet and method. The paper expects 2
(quadratic in the fleet); 1 is linear.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Collection, Sequence
from pathlib import Path

import numpy as np

from hompc.bench.machine import REFERENCE_WORKLOAD, _meta, _own_peak_rss_mb, host_reference
from hompc.bench.runner import _emit, sweep
from hompc.errors import TaskError

__all__ = [
    "SWAP_ROBOTS",
    "SWAP_FLEETS",
    "SWAP_METHODS",
    "SWAP_BUDGET_S",
    "CROWDED_ROBOT_FRACTION",
    "CROWDED_RADIUS_FRACTION",
    "CROWDED_DEFINITION",
    "TARGET_SWAP",
    "StepRecorder",
    "swap_case_id",
    "swap_cases",
    "bench_swap",
    "crowded_mask",
    "distance_fields",
    "growth_fit",
    "growth_fits",
    "target_rows",
    "merge_swap",
    "swap_document",
    "write_swap",
    "load_swap",
]

#: Fleet sizes of the default sweep (the issue's).
SWAP_ROBOTS = (10, 20, 40, 100, 200)
#: The fleets of the scenario.
SWAP_FLEETS = ("omni", "mixed")
#: The strict hierarchy and its weighted baseline.
SWAP_METHODS = ("hierarchical", "weighted")
#: Seconds per case (a whole run) before it is stopped.
SWAP_BUDGET_S = 900.0

#: A step is crowded when at least this share of the robots ...
CROWDED_ROBOT_FRACTION = 0.5
#: ... is within this fraction of the circle radius ``R`` of the centre (measured state).
CROWDED_RADIUS_FRACTION = 0.5
CROWDED_DEFINITION = (
    f"steps whose measured state has at least {CROWDED_ROBOT_FRACTION:.0%} of the robots within "
    f"{CROWDED_RADIUS_FRACTION:g} R of the centre (R: the circle radius)"
)

#: The issue's targets (hierarchical method, ``OPENBLAS_NUM_THREADS=1``, one core).
TARGET_SWAP = (
    {"n_r": 100, "fleet": "omni", "key": "rtf_p95", "below": 1.0},
    {"n_r": 100, "fleet": "omni", "key": "rtf_median", "below": 0.5},
    {"n_r": 50, "fleet": "mixed", "key": "rtf_p95", "below": 1.0},
    {"n_r": 40, "fleet": "omni", "key": "rtf_p95", "below": 0.25},
)
#: Targets for every run: no pair closer than ``d_s - 1 mm``, every goal reached, memory.
TARGET_EVERY_RUN = {"min_distance_m_at_least": 0.5 - 1e-3, "peak_rss_mb_below": 2048.0}
#: A pair at least ``d_s`` minus this apart counts as separated [m].
SEPARATION_TOLERANCE_M = 1e-3


# -- the child ------------------------------------------------------------------------------


class StepRecorder:
    """An event of :func:`hompc.sim.simulate` (the hooks of :class:`hompc.sim.Event`) that records each step.

    Args:
        collision_tasks: the swap's :class:`~hompc.tasks.CollisionAvoidance` tasks.
        radius_m: the circle radius ``R``.
        emit: print one JSON progress line per step (the benchmark child does).
        check_priority: call ``check_priority()`` on every hierarchical step.

    After the run, :attr:`rows` holds one dict per step (see the module docstring).
    """

    def __init__(self, collision_tasks, radius_m: float, *, emit: bool = False, check_priority: bool = True) -> None:
        self.collision_tasks = tuple(collision_tasks)
        self.radius_m = float(radius_m)
        self.emit = emit
        self.check = check_priority
        self.rows: list[dict] = []

    def start(self, mpc, states, t0) -> None:
        self.rows = []
        self._clock = None

    def before_step(self, t, states, mpc) -> list:
        self._clock = (time.perf_counter(), time.process_time())
        return []

    def signals(self) -> dict:
        return {}

    def after_step(self, t, dt, states, inputs, new_states, mpc) -> list:
        wall, cpu = time.perf_counter(), time.process_time()
        res = mpc.last_result
        kept = sum(task.last_rows[0] for task in self.collision_tasks)
        total = sum(task.last_rows[1] for task in self.collision_tasks)
        before = _positions(mpc, states)
        after = _positions(mpc, new_states)
        row = {
            "k": len(self.rows),
            "t": float(t),
            "step_s": float(res.step_time),
            "setup_s": float(res.setup_time),
            "solve_s": float(res.solve_time),
            "rows_kept": int(kept),
            "rows_all": int(total),
            "centre_fraction": float(
                np.mean(np.linalg.norm(before, axis=1) <= CROWDED_RADIUS_FRACTION * self.radius_m)
            ),
            "min_distance_m": _min_distance(after),
            "priority_ok": None,
            # CPU time this process got over the step and the plant, per second of wall time:
            # about 1 on an idle core, lower when other work takes the core (a noisy measurement)
            "cpu_share": _share(self._clock, wall, cpu),
        }
        check = getattr(res.solution, "check_priority", None)
        if self.check and check is not None:
            try:
                check()
                row["priority_ok"] = True
            except Exception as exc:  # noqa: BLE001 - a failed check is reported, the run goes on
                row["priority_ok"] = False
                row["priority_error"] = str(exc)[:300]
        if self.emit:
            _emit({**row, "peak_rss_mb": _own_peak_rss_mb()})
        self.rows.append(row)
        return []


def _share(clock, wall: float, cpu: float) -> float | None:
    if clock is None or wall - clock[0] <= 0:
        return None
    return float((cpu - clock[1]) / (wall - clock[0]))


def _positions(mpc, states) -> np.ndarray:
    return np.array([np.asarray(s)[list(m.position)] for m, s in zip(mpc.fleet, states)], dtype=float)


def _min_distance(P: np.ndarray) -> float | None:
    if P.shape[0] < 2:
        return None
    i, j = np.triu_indices(P.shape[0], k=1)
    return float(np.min(np.linalg.norm(P[i] - P[j], axis=1)))


def _parameters(case: dict):
    from hompc.scenarios import circle_swap as cs

    overrides = {"n_robots": int(case["n_r"]), "fleet": case["fleet"], "seed": int(case.get("seed", 0))}
    if case.get("n_c") is not None:
        overrides["horizon"] = int(case["n_c"])
    if case.get("duration_s") is not None:
        overrides["duration_s"] = float(case["duration_s"])
    return cs.Parameters(**overrides)


def _swap_child(case: dict) -> dict:
    """Run one whole swap; print a progress line per step; return the KPIs (the parent builds the record)."""
    from hompc.scenarios import circle_swap as cs
    from hompc.sim import simulate

    p = _parameters(case)
    reference = host_reference()  # how fast the host runs now, before the case loads it
    mpc, tasks = cs.build(case["method"], float(case.get("kappa", 10.0)), p)
    states = cs.initial_states(p, list(mpc.fleet))
    _emit(
        {
            "ready": True,
            "host_reference_ms": reference["ms"],
            "n": int(mpc.layout.n),
            "steps_planned": int(round(p.duration / p.dt_s)),
            "radius_m": p.radius,
            "dt": p.dt_s,
            "n_c": p.horizon,
            "duration_s": p.duration,
            "safety_distance_m": p.safety_distance_m,
            "initial_min_distance_m": _min_distance(_positions(mpc, states)),
            "peak_rss_mb": _own_peak_rss_mb(),
        }
    )
    recorder = StepRecorder(tasks["collision"], p.radius, emit=True, check_priority=case.get("check_priority", True))
    sim = simulate(mpc, states, p.duration, substeps=p.substeps, events=[recorder], progress=False)
    after = host_reference()["ms"]  # the host may have slowed down during the run
    return {"kpis": cs.kpis(sim, p), "peak_rss_mb": _own_peak_rss_mb(), "host_reference_after_ms": after, **_meta()}


# -- the parent -----------------------------------------------------------------------------


def swap_case_id(n_r: int, fleet: str, method: str, seed: int = 0, n_c: int = 4) -> str:
    """The key of a case in the records and the side ``.npz``: ``omni-n40-c4-hierarchical-s0``."""
    return f"{fleet}-n{int(n_r)}-c{int(n_c)}-{method}-s{int(seed)}"


def _check_choice(name: str, values, choices) -> list:
    values = list(values)
    bad = [v for v in values if v not in choices]
    if bad:
        raise TaskError(f"bench rtf --scenario circle-swap: {name} {bad[0]!r} is not one of {', '.join(choices)}")
    return values


def swap_cases(
    robots: Sequence[int] = SWAP_ROBOTS,
    fleets: Sequence[str] = ("omni",),
    methods: Sequence[str] = SWAP_METHODS,
    seeds: Sequence[int] = (0,),
    *,
    horizon: int = 4,
    duration_s: float | None = None,
    budget_s: float | None = SWAP_BUDGET_S,
    kappa: float = 10.0,
    check_priority: bool = True,
) -> list[dict]:
    """The cases, largest fleets first (they set the wall time).

    Raises:
        TaskError: an unknown fleet or method, or ``N < 1``, naming the value and the choices.
    """
    fleets = _check_choice("fleet", fleets, SWAP_FLEETS)
    methods = _check_choice("method", methods, SWAP_METHODS)
    robots = list(robots)
    for n in robots:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise TaskError(f"bench rtf --scenario circle-swap: robots must be integers >= 1, got {n!r}")
    if duration_s is not None and not duration_s > 0:
        raise TaskError(f"bench rtf --scenario circle-swap: duration must be positive, got {duration_s!r}")
    cases = []
    for n in robots:
        for fleet in fleets:
            for method in methods:
                for seed in seeds:
                    cases.append(
                        {
                            "kind": "swap",
                            "case_id": swap_case_id(n, fleet, method, seed, horizon),
                            "n_r": int(n),
                            "n_c": int(horizon),
                            "fleet": fleet,
                            "method": method,
                            "seed": int(seed),
                            "kappa": float(kappa),
                            "duration_s": duration_s,
                            "budget_s": budget_s,
                            "check_priority": bool(check_priority),
                        }
                    )
    return sorted(cases, key=lambda c: (-c["n_r"], c["fleet"], c["method"], c["seed"]))


def crowded_mask(centre_fraction) -> np.ndarray:
    """(T,) the crowded steps (:data:`CROWDED_DEFINITION`) from the per-step share of robots near the centre."""
    return np.asarray(centre_fraction, dtype=float) >= CROWDED_ROBOT_FRACTION


def _percentiles(step_s: np.ndarray, dt: float) -> dict:
    if step_s.size == 0:
        return dict.fromkeys(("step_median_ms", "step_p95_ms", "step_max_ms", "rtf_median", "rtf_p95", "rtf_max"), None)
    values = {"median": np.median(step_s), "p95": np.percentile(step_s, 95), "max": np.max(step_s)}
    out = {f"step_{k}_ms": 1e3 * float(v) for k, v in values.items()}
    out.update({f"rtf_{k}": float(v) / dt for k, v in values.items()})
    return out


def _swap_record(out: dict) -> tuple[dict, dict]:
    """One record and its per-step arrays from a :func:`~hompc.bench.runner.run_case` output."""
    case = out["case"]
    ready = next((p for p in out["progress"] if p.get("ready")), {})
    steps = [p for p in out["progress"] if "step_s" in p]
    dt = float(ready.get("dt", 0.05))
    arrays = {
        "step_s": np.array([p["step_s"] for p in steps], dtype=float),
        "setup_s": np.array([p["setup_s"] for p in steps], dtype=float),
        "solve_s": np.array([p["solve_s"] for p in steps], dtype=float),
        "cpu_share": np.array([np.nan if p.get("cpu_share") is None else p["cpu_share"] for p in steps], dtype=float),
        "rows_kept": np.array([p["rows_kept"] for p in steps], dtype=np.int64),
        "rows_all": np.array([p["rows_all"] for p in steps], dtype=np.int64),
        "centre_fraction": np.array([p["centre_fraction"] for p in steps], dtype=float),
        "min_distance_m": np.array(
            [np.nan if p["min_distance_m"] is None else p["min_distance_m"] for p in steps], dtype=float
        ),
    }
    step_s = arrays["step_s"]
    crowded = crowded_mask(arrays["centre_fraction"])
    result = out["records"][0] if out["status"] == "ok" and out["records"] else None
    rec = {
        "case_id": case["case_id"],
        "scenario": "circle-swap",
        "n_r": case["n_r"],
        "n_c": ready.get("n_c", case.get("n_c")),
        "n": ready.get("n"),
        "fleet": case["fleet"],
        "method": case["method"],
        "seed": case["seed"],
        "kappa": case["kappa"] if case["method"] == "weighted" else None,
        "dt": dt,
        "duration_s": ready.get("duration_s"),
        "radius_m": ready.get("radius_m"),
        "safety_distance_m": ready.get("safety_distance_m"),
        "status": out["status"],
        "steps": int(step_s.size),
        "steps_planned": ready.get("steps_planned"),
        "complete": result is not None,
        **_percentiles(step_s, dt),
    }
    pending = None
    if out["status"] == "over budget":
        # the step running when the case was stopped began when the last line arrived
        started = [p["arrived_s"] for p in out["progress"]]
        pending = out["elapsed_s"] - max(started) if started else None
        if pending is not None and (rec["step_max_ms"] is None or 1e3 * pending > rec["step_max_ms"]):
            rec["step_max_ms"], rec["rtf_max"] = 1e3 * pending, pending / dt
        rec["step_max_is_lower_bound"] = True
    rec["unfinished_step_s"] = pending
    rec["peak_rss_mb"] = out["peak_rss_mb"] if result is None else max(out["peak_rss_mb"] or 0, result["peak_rss_mb"])
    kp = result["kpis"] if result else {}
    distances = arrays["min_distance_m"][np.isfinite(arrays["min_distance_m"])]
    so_far = [d for d in (ready.get("initial_min_distance_m"), *distances.tolist()) if d is not None]
    rec.update(
        min_inter_robot_distance_m=kp.get("min_inter_robot_distance_m", min(so_far) if so_far else None),
        goals_reached=kp.get("goals_reached"),
        goals_reachable=kp.get("goals_reachable"),
        reachable_goals_reached=kp.get("reachable_goals_reached"),
        time_all_goals_s=kp.get("time_all_goals_s"),
        max_final_goal_error_m=kp.get("max_final_goal_error_m"),
        max_collision_slack=kp.get("max_collision_slack"),
        steps_with_collision_slack=kp.get("steps_with_collision_slack"),
    )
    rec.update(distance_fields(arrays["min_distance_m"], ready.get("initial_min_distance_m"), dt,
                               ready.get("safety_distance_m", 0.5)))  # fmt: skip
    crowd = step_s[crowded]
    times = dt * np.flatnonzero(crowded)
    rec["crowded"] = {
        "definition": CROWDED_DEFINITION,
        "steps": int(crowd.size),
        "first_s": float(times[0]) if times.size else None,
        "last_s": float(times[-1]) if times.size else None,
        **{k: v for k, v in _percentiles(crowd, dt).items() if not k.endswith("max")},
        "step_max_ms": 1e3 * float(crowd.max()) if crowd.size else None,
    }
    kept, every = arrays["rows_kept"], arrays["rows_all"]
    rec["collision_rows"] = {
        "all_pairs": int(every.max()) if every.size else None,
        "kept_median": float(np.median(kept)) if kept.size else None,
        "kept_max": int(kept.max()) if kept.size else None,
        "kept_crowded_median": float(np.median(kept[crowded])) if crowd.size else None,
        "kept_share_max": float(np.max(kept / np.maximum(every, 1))) if kept.size else None,
    }
    checked = [p["priority_ok"] for p in steps if p.get("priority_ok") is not None]
    failure = next((p.get("priority_error") for p in steps if p.get("priority_ok") is False), None)
    share = arrays["cpu_share"][np.isfinite(arrays["cpu_share"])]
    rec["cpu_share"] = {
        "median": float(np.median(share)) if share.size else None,
        "p05": float(np.percentile(share, 5)) if share.size else None,
        "crowded_median": float(np.median(share[crowded[np.isfinite(arrays["cpu_share"])]]))
        if share.size and crowded[np.isfinite(arrays["cpu_share"])].any()
        else None,
    }
    rec["priority"] = {
        "checked_steps": len(checked),
        "passed_every_step": (all(checked) if checked else None),
        "first_failure": failure,
    }
    before, after = ready.get("host_reference_ms"), (result or {}).get("host_reference_after_ms")
    rec["host_reference"] = {"before_ms": before, "after_ms": after, "workload": REFERENCE_WORKLOAD}
    known = [v for v in (before, after) if v is not None]
    rec["host_reference_ms"] = max(known) if known else None  # the slower of the two (see host_reference)
    rec["runs"], rec["discarded_host_reference_ms"] = 1, []
    rec["elapsed_s"] = out["elapsed_s"]
    rec["budget_s"] = case.get("budget_s")
    rec["worker_pid"] = out["worker_pid"]
    rec["error"] = out["stderr"][-500:] if out["status"] == "error" else ""
    if result:
        rec.update(machine=result["machine"], versions=result["versions"], measured_at=result["measured_at"])
        rec["source"] = result.get("source")
    else:
        rec.update(_meta())
    return rec, arrays


def distance_fields(min_distance_m, initial_m: float | None, dt: float, safety_distance_m: float) -> dict:
    """The start's smallest pair distance and the smallest one once the fleet is separated.

    The issue's jitter (up to 2 degrees at radius ``R = N / 4``, while neighbours are ``pi / 2`` m
    apart) starts some neighbours closer than ``d_s`` at large ``N`` (seed 0: 0.42 m at N = 80,
    0.09 m at N = 100); the collision level then separates them first. "Separated"
    is the first plant sample after a step (``min_distance_m[k]``, at ``(k + 1) dt``) with every
    pair at least ``d_s - 1 mm`` apart; ``min_distance_once_separated_m`` is the smallest pair
    distance from then on (``None`` if that never happens).
    """
    d = np.asarray(min_distance_m, dtype=float)
    out = {
        "initial_min_inter_robot_distance_m": initial_m,
        "separated_at_s": None,
        "min_distance_once_separated_m": None,
    }
    if initial_m is None:  # one robot, or no start reported
        return out
    floor = safety_distance_m - SEPARATION_TOLERANCE_M
    if initial_m >= floor:
        out["separated_at_s"] = 0.0
        out["min_distance_once_separated_m"] = float(min([initial_m, *d[np.isfinite(d)].tolist()]))
        return out
    ok = np.flatnonzero(d >= floor)
    if ok.size:
        out["separated_at_s"] = float((ok[0] + 1) * dt)
        out["min_distance_once_separated_m"] = float(np.nanmin(d[ok[0] :]))
    return out


def bench_swap(
    robots: Sequence[int] = SWAP_ROBOTS,
    fleets: Sequence[str] = ("omni",),
    methods: Sequence[str] = SWAP_METHODS,
    seeds: Sequence[int] = (0,),
    *,
    horizon: int = 4,
    duration_s: float | None = None,
    budget_s: float | None = SWAP_BUDGET_S,
    workers: int | None = None,
    scheduler: str | None = None,
    kappa: float = 10.0,
    check_priority: bool = True,
    skip: Collection[str] = (),
    on_record: Callable[[dict, dict], None] | None = None,
    retry_slower: float | None = None,
    retries: int = 2,
) -> tuple[list[dict], dict[str, dict[str, np.ndarray]]]:
    """Every case as a whole run in a fresh process.

    Args:
        skip: ``case_id`` values not to run (e.g. those already recorded).
        on_record: called with ``(record, arrays)`` of each case as soon as it ends, and again
            when a later run of it is kept instead.
        retry_slower: run again the cases whose host reference is more than this many times the
            lowest of the sweep (``None``: never); see the module.
        retries: at most this many more runs per case.

    Returns:
        ``(records, steps)``: one record per case (sorted by fleet, method, ``n_r``, seed) and,
        by ``case_id``, its per-step arrays (``step_s``, ``rows_kept``, ``rows_all``,
        ``centre_fraction``, ``min_distance_m``, ``setup_s``, ``solve_s``).
    """
    cases = swap_cases(
        robots,
        fleets,
        methods,
        seeds,
        horizon=horizon,
        duration_s=duration_s,
        budget_s=budget_s,
        kappa=kappa,
        check_priority=check_priority,
    )
    if retry_slower is not None and not retry_slower >= 1.0:
        raise TaskError(f"bench rtf --scenario circle-swap: retry_slower must be at least 1, got {retry_slower!r}")
    cases = [c for c in cases if c["case_id"] not in set(skip)]
    kept: dict[str, dict] = {}
    steps: dict = {}

    def done(out: dict) -> None:
        rec, arrays = _swap_record(out)
        old = kept.get(rec["case_id"])
        if old is not None:  # a run again: keep the one the host ran faster, by the reference alone
            rec["runs"] = old["runs"] + 1
            if _slower(rec, old):
                old["runs"] = rec["runs"]
                old["discarded_host_reference_ms"].append(rec["host_reference_ms"])
                if on_record is not None:
                    on_record(old, steps[old["case_id"]])
                return
            rec["discarded_host_reference_ms"] = [*old["discarded_host_reference_ms"], old["host_reference_ms"]]
        rec["retry_slower"] = retry_slower
        kept[rec["case_id"]] = rec
        steps[rec["case_id"]] = arrays
        if on_record is not None:
            on_record(rec, arrays)

    if cases:
        sweep(cases, workers=workers, scheduler=scheduler, budget_s=budget_s, on_result=done)
    for _ in range(retries if retry_slower is not None else 0):
        again = _slow_cases(cases, kept, retry_slower)
        if not again:
            break
        sweep(again, workers=workers, scheduler=scheduler, budget_s=budget_s, on_result=done)
    return _sorted(kept.values()), steps


def _slower(a: dict, b: dict) -> bool:
    """Whether record ``a``'s host reference is slower than ``b``'s (a missing one counts as slowest)."""
    inf = float("inf")
    ra, rb = a.get("host_reference_ms"), b.get("host_reference_ms")
    return (inf if ra is None else ra) >= (inf if rb is None else rb)


def _slow_cases(cases: Sequence[dict], kept: dict[str, dict], factor: float) -> list[dict]:
    """The cases whose kept run's host reference exceeds ``factor`` times the lowest of them all."""
    refs = [r["host_reference_ms"] for r in kept.values() if r.get("host_reference_ms")]
    if not refs:
        return []
    limit = factor * min(refs)
    return [c for c in cases if c["case_id"] in kept and (kept[c["case_id"]].get("host_reference_ms") or 0.0) > limit]


def _sorted(records: Sequence[dict]) -> list[dict]:
    return sorted(records, key=lambda r: (r["fleet"], r["method"], r["n_c"], r["n_r"], r["seed"]))


# -- growth and targets ---------------------------------------------------------------------


def growth_fit(
    records: Sequence[dict],
    fleet: str = "omni",
    method: str = "hierarchical",
    *,
    phase: str = "crowded",
    statistic: str = "step_median_ms",
    include_partial: bool = False,
) -> dict | None:
    """Least-squares slope of ``log(step time)`` against ``log N`` for one fleet and method.

    Args:
        records: swap records.
        phase: ``"crowded"`` (the crowded steps) or ``"run"`` (every step).
        statistic: ``step_median_ms`` or ``step_p95_ms``.
        include_partial: also use cases stopped by their budget (their crowded phase may be cut).

    Returns:
        ``{"fleet", "method", "phase", "statistic", "robots", "values_ms", "slope", "intercept"}``
        (``values_ms = exp(intercept) N^slope``), or ``None`` with fewer than two fleet sizes.
    """
    if phase not in ("crowded", "run"):
        raise TaskError(f"growth_fit: phase {phase!r} is not one of crowded, run")
    pts: dict[int, list[float]] = {}
    for r in records:
        if r["fleet"] != fleet or r["method"] != method or (not r.get("complete") and not include_partial):
            continue
        value = (r["crowded"] if phase == "crowded" else r).get(statistic)
        if value is not None and value > 0:
            pts.setdefault(int(r["n_r"]), []).append(float(value))
    if len(pts) < 2:
        return None
    n = np.array(sorted(pts), dtype=float)
    y = np.array([np.median(pts[int(k)]) for k in n])
    slope, intercept = np.polyfit(np.log(n), np.log(y), 1)
    return {
        "fleet": fleet,
        "method": method,
        "phase": phase,
        "statistic": statistic,
        "robots": [int(k) for k in n],
        "values_ms": y.tolist(),
        "slope": float(slope),
        "intercept": float(intercept),
    }


def growth_fits(records: Sequence[dict]) -> list[dict]:
    """:func:`growth_fit` of the crowded median for every fleet and method present (two sizes or more)."""
    combos = sorted({(r["fleet"], r["method"]) for r in records})
    fits = [growth_fit(records, f, m) for f, m in combos]
    return [f for f in fits if f is not None]


def target_rows(records: Sequence[dict]) -> list[dict]:
    """The issue's targets beside the hierarchical measurements: one row per target, ``met`` and the margin.

    ``missing`` rows are targets whose case is not in the records. A case stopped by its budget
    cannot meet a target (its numbers cover only the steps it finished).
    """
    rows = []
    for t in TARGET_SWAP:
        rec = next(
            (r for r in records if r["n_r"] == t["n_r"] and r["fleet"] == t["fleet"] and r["method"] == "hierarchical"),
            None,
        )
        row = {"target": f"{t['fleet']} N = {t['n_r']}: {t['key']} < {t['below']:g}", "case_id": None}
        if rec is None:
            row.update(measured=None, met=None, note="not measured")
        else:
            value = rec.get(t["key"])
            met = value is not None and rec["complete"] and value < t["below"]
            ratio = "" if value is None else f"{value / t['below']:.3g}x the target"
            if met:
                note = "met"
            elif not rec["complete"]:
                note = f"stopped by the budget after {rec['steps']}/{rec['steps_planned']} steps"
                note += f"; over those steps {ratio}" if ratio else ""
            else:
                note = f"missed: {ratio}" if ratio else "missed: no value"
            row.update(case_id=rec["case_id"], measured=value, met=met, note=note)
        rows.append(row)
    for r in records:
        if r["method"] != "hierarchical":
            continue
        misses, notes = [], []
        floor = TARGET_EVERY_RUN["min_distance_m_at_least"]
        start = r.get("initial_min_inter_robot_distance_m")
        if start is not None and start < floor:
            # the starts themselves are closer than d_s: judge the run from when the fleet is apart
            notes.append(f"the starts are {start:.3f} m apart (jitter), closer than d_s")
            sep = r.get("min_distance_once_separated_m")
            if sep is None:
                misses.append("never separated")
            elif sep < floor:
                misses.append(f"min distance {sep:.4f} m after separating at {r['separated_at_s']:.2f} s")
            else:
                notes.append(f"separated at {r['separated_at_s']:.2f} s, then at least {sep:.4f} m")
        elif r["min_inter_robot_distance_m"] is not None and r["min_inter_robot_distance_m"] < floor:
            misses.append(f"min distance {r['min_inter_robot_distance_m']:.4f} m")
        if not r["complete"]:
            misses.append(f"{r['status']} after {r['steps']}/{r['steps_planned']} steps (goals unknown)")
        elif r["goals_reached"] is None or r["goals_reached"] < r["n_r"]:
            reachable, of_them = r.get("goals_reachable"), r.get("reachable_goals_reached")
            if reachable is not None and reachable < r["n_r"]:
                misses.append(
                    f"goals {r['goals_reached']}/{r['n_r']} ({r['n_r'] - reachable} goals lie closer than"
                    f" d_s + 0.2 m to another and cannot all be reached; {of_them}/{reachable} of the others)"
                )
            else:
                misses.append(f"goals {r['goals_reached']}/{r['n_r']}")
        if r["peak_rss_mb"] is not None and r["peak_rss_mb"] >= TARGET_EVERY_RUN["peak_rss_mb_below"]:
            misses.append(f"peak RSS {r['peak_rss_mb']:.0f} MB")
        if r["priority"]["passed_every_step"] is False:
            misses.append("check_priority failed")
        rows.append(
            {
                "target": f"{r['fleet']} N = {r['n_r']}: distance >= d_s - 1 mm, all goals, < 2 GB, priorities",
                "case_id": r["case_id"],
                "measured": None,
                "met": not misses,
                "note": ("met" if not misses else "missed: " + ", ".join(misses)) + "".join(f"; {n}" for n in notes),
            }
        )
    return rows


# -- the files ------------------------------------------------------------------------------


def swap_document(records: Sequence[dict], steps_file: str | None = None) -> dict:
    """What ``--json`` writes: the records, the crowded-phase definition, the growth fits and targets."""
    records = _sorted(records)
    return {
        "scenario": "circle-swap",
        "crowded_definition": CROWDED_DEFINITION,
        "steps_file": steps_file,
        "growth": growth_fits(records),
        "targets": target_rows(records),
        "records": records,
    }


def load_swap(path: str | Path) -> tuple[dict, dict[str, dict[str, np.ndarray]]]:
    """Read ``--json`` and its side ``.npz`` of per-step arrays (``{}`` if absent)."""
    import json

    path = Path(path)
    doc = json.loads(path.read_text())
    steps: dict[str, dict[str, np.ndarray]] = {}
    side = path.with_name(doc["steps_file"]) if doc.get("steps_file") else None
    if side is not None and side.exists():
        with np.load(side) as z:
            for key in z.files:
                case_id, name = key.split("__", 1)
                steps.setdefault(case_id, {})[name] = z[key]
    return doc, steps


def merge_swap(old: tuple[dict, dict], records: Sequence[dict], steps: dict) -> tuple[list[dict], dict]:
    """The old records and arrays with those of the same ``case_id`` replaced by the new ones."""
    doc, old_steps = old
    by_id = {r["case_id"]: r for r in doc.get("records", [])}
    by_id.update({r["case_id"]: r for r in records})
    merged_steps = {k: v for k, v in old_steps.items() if k in by_id}
    merged_steps.update(steps)
    return _sorted(by_id.values()), merged_steps


def write_swap(path: str | Path, records: Sequence[dict], steps: dict, *, merge: bool = False) -> list[Path]:
    """Write the JSON document and the side ``<stem>_steps.npz``; with ``merge``, into the existing ones."""
    import json

    from hompc.scenarios.base import jsonable

    path = Path(path)
    if merge and path.exists():
        records, steps = merge_swap(load_swap(path), records, steps)
    side = path.with_name(path.stem + "_steps.npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(jsonable(swap_document(records, side.name)), indent=1) + "\n")
    packed = {}
    for case_id, arrays in steps.items():
        for name, values in arrays.items():
            values = np.asarray(values)
            packed[f"{case_id}__{name}"] = (
                values.astype(np.float32) if values.dtype.kind == "f" else values.astype(np.int32)
            )
    np.savez_compressed(side, **packed)
    return [path, side]
