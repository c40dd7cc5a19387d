"""Beyond the paper, coupled fleets (chapter 8): the circle swap, its scaling and the weighted baseline.

Everything measured comes from the committed records of ``python -m hompc bench rtf
--scenario circle-swap`` (``bench/rtf_swap.json`` and its per-step arrays
``bench/rtf_swap_steps.npz``, read by :func:`load_swap_bench`) and of Fig. 7 (``bench/rtf.json``,
the decoupled coverage fleet). Small swaps run live (:func:`run_swaps`) for the animation and
for hierarchical against weighted. Nothing here measures step times.

* :func:`plot_scaling`: RTF (median, p95) against ``N`` for the coupled swap and the decoupled
  Fig. 7 fleet, log-log, with the paper's quadratic claim as a reference; and the crowded-phase
  median step time against ``N`` with the fitted slopes (:func:`hompc.bench.swap.growth_fit`);
* :func:`plot_steps_over_run`: step time and the collision rows kept by the reach bound against
  those of all pairs, over a run, the crowded phase shaded;
* :func:`plot_min_distance`: the smallest pair distance over time, hierarchical against
  weighted, ``d_s`` marked;
* :func:`swap_animation`: the swap animated (:func:`hompc.figures.animation.animate_fleet`), each
  robot with its keep-out disc of radius ``d_s / 2`` (two discs touch at distance ``d_s``);
* :func:`scaling_frame`, :func:`target_frame`: the records and the issue's targets as tables.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from hompc.bench.swap import crowded_mask, growth_fit, load_swap, target_rows
from hompc.figures.animation import animate_fleet
from hompc.figures.common import BENCH_DIR, robot_colors, save_figure, write_table

__all__ = [
    "SwapBench",
    "load_swap_bench",
    "decoupled_rtf",
    "scaling_frame",
    "before_after_frame",
    "target_frame",
    "min_distance_series",
    "run_swaps",
    "plot_scaling",
    "plot_steps_over_run",
    "plot_min_distance",
    "swap_animation",
    "make",
]

_METHOD_COLORS = {"hierarchical": "tab:blue", "weighted": "tab:orange"}
_FLEET_MARKERS = {"omni": "o", "mixed": "s"}


class SwapBench:
    """The committed swap records: ``doc`` (the JSON document) and ``steps`` (``case_id`` -> per-step arrays)."""

    def __init__(self, doc: dict, steps: dict[str, dict[str, np.ndarray]]) -> None:
        self.doc = doc
        self.steps = steps

    @property
    def records(self) -> list[dict]:
        return self.doc["records"]

    def record(self, n_r: int, fleet: str = "omni", method: str = "hierarchical") -> dict:
        """The record of one case (seed 0 first)."""
        for r in sorted(self.records, key=lambda r: r["seed"]):
            if (r["n_r"], r["fleet"], r["method"]) == (n_r, fleet, method):
                return r
        have = ", ".join(f"{r['fleet']} {r['n_r']} {r['method']}" for r in self.records)
        raise KeyError(f"no swap record for {fleet} N = {n_r} {method}; recorded: {have}")


def load_swap_bench(folder: str | Path | None = None, name: str = "rtf_swap") -> SwapBench:
    """Read ``bench/<name>.json`` and its side ``.npz``."""
    return SwapBench(*load_swap(Path(folder or BENCH_DIR) / f"{name}.json"))


def decoupled_rtf(records: Sequence[dict] | None = None, n_c: int = 4) -> pd.DataFrame:
    """Fig. 7's coverage fleet at horizon ``n_c``: RTF median and p95 of the timed steps per ``n_r``."""
    if records is None:
        records = json.loads((BENCH_DIR / "rtf.json").read_text())
    rows = []
    for r in records:
        if r["n_c"] != n_c or not r.get("step_s"):
            continue
        step = np.asarray(r["step_s"], dtype=float)
        rate = float(r.get("rate_hz", 20.0))
        rows.append(
            {
                "n_r": r["n_r"],
                "steps": step.size,
                "rtf_median": float(np.median(step)) * rate,
                "rtf_p95": float(np.percentile(step, 95)) * rate,
            }
        )
    return pd.DataFrame(rows).sort_values("n_r").set_index("n_r")


def scaling_frame(records: Sequence[dict]) -> pd.DataFrame:
    """One row per swap case: step percentiles (whole run and crowded phase), RTF, KPIs, rows, status."""
    rows = []
    for r in records:
        rows.append(
            {
                "fleet": r["fleet"],
                "method": r["method"],
                "N": r["n_r"],
                "steps": f"{r['steps']}/{r['steps_planned']}",
                "median [ms]": r["step_median_ms"],
                "p95 [ms]": r["step_p95_ms"],
                "max [ms]": r["step_max_ms"],
                "RTF median": r["rtf_median"],
                "RTF p95": r["rtf_p95"],
                "crowded median [ms]": r["crowded"]["step_median_ms"],
                "crowded p95 [ms]": r["crowded"]["step_p95_ms"],
                "rows kept (max) / all": f"{r['collision_rows']['kept_max']} / {r['collision_rows']['all_pairs']}",
                "goals": f"{r['goals_reached']}/{r['n_r']}" if r["goals_reached"] is not None else "-",
                "min distance [m]": r["min_inter_robot_distance_m"],
                "priorities checked": {True: "every step", False: "FAILED", None: "-"}[
                    r["priority"]["passed_every_step"]
                ],
                "peak RSS [MB]": r["peak_rss_mb"],
                "CPU share, crowded": (r.get("cpu_share") or {}).get("crowded_median"),
                "status": r["status"],
            }
        )
    return pd.DataFrame(rows).set_index(["fleet", "method", "N"])


def before_after_frame(records: Sequence[dict], before: Sequence[dict] | None = None) -> pd.DataFrame:
    """The hierarchical cases of both records: step median, p95 and max before the crowded-phase
    solver work (``bench/rtf_swap_before.json``, solver of commit 0094f57) and now, their ratios,
    and the CPU each was measured on."""
    if before is None:
        before = json.loads((BENCH_DIR / "rtf_swap_before.json").read_text())["records"]
    old = {r["case_id"]: r for r in before if r["method"] == "hierarchical"}
    rows = []
    for r in records:
        b = old.get(r["case_id"])
        if b is None:
            continue
        row = {"fleet": r["fleet"], "N": r["n_r"]}
        for key, label in (("step_median_ms", "median"), ("step_p95_ms", "p95"), ("step_max_ms", "max")):
            row[f"{label} before [ms]"] = b[key]
            row[f"{label} now [ms]"] = r[key]
            row[f"{label} before / now"] = b[key] / r[key] if b[key] and r[key] else np.nan
        row["complete before / now"] = f"{b['complete']} / {r['complete']}"
        row["machine before / now"] = f"{_cpu(b)} / {_cpu(r)}"  # a ratio across CPUs carries their speeds too
        rows.append(row)
    return pd.DataFrame(rows).set_index(["fleet", "N"]).sort_index()


def _cpu(record: dict) -> str:
    """The CPU a record was measured on (``"?"`` if it does not say)."""
    return (record.get("machine") or {}).get("cpu", "?")


def target_frame(records: Sequence[dict]) -> pd.DataFrame:
    """The issue's targets beside the measurements (:func:`hompc.bench.swap.target_rows`)."""
    return pd.DataFrame(target_rows(records)).set_index("target")


def min_distance_series(sim) -> tuple[np.ndarray, np.ndarray]:
    """``(times (T+1,), smallest pair distance of the plant at each sample (T+1,))``."""
    _, D = sim.pair_distances()
    return sim.times, D.min(axis=1)


def run_swaps(n_robots: int = 12, methods: Sequence[str] = ("hierarchical", "weighted"), **overrides) -> dict:
    """Live swaps, one per method: ``method -> SwapResult`` (:func:`hompc.scenarios.circle_swap.run`)."""
    from hompc.scenarios import circle_swap

    return {m: circle_swap.run(m, n_robots=n_robots, **overrides) for m in methods}


def _loglog(ax) -> None:
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.set_xlabel("number of robots N")


def plot_scaling(bench: SwapBench, decoupled: pd.DataFrame | None = None, fleets: Sequence[str] = ("omni", "mixed")):
    """Left: RTF against ``N``, coupled and decoupled, with ``N^2``; right: crowded median step with fitted slopes.

    Open triangles are cases stopped by their budget (their numbers cover the steps they finished).
    The ``N^2`` line (the paper's claim) passes through the hierarchical omni median at the smallest ``N``.
    """
    decoupled = decoupled_rtf() if decoupled is None else decoupled
    fig, (ax, ax_c) = plt.subplots(1, 2, figsize=(11.5, 6.0))
    recs = bench.records
    for fleet in fleets:
        for method, color in _METHOD_COLORS.items():
            cases = sorted((r for r in recs if r["fleet"] == fleet and r["method"] == method), key=lambda r: r["n_r"])
            if not cases:
                continue
            mk = _FLEET_MARKERS.get(fleet, "o")
            label = f"swap, {fleet}, {method}"
            for key, ls, alpha in (("rtf_median", "-", 1.0), ("rtf_p95", ":", 0.8)):
                done = [r for r in cases if r["complete"] and r[key] is not None]
                cut = [r for r in cases if not r["complete"] and r[key] is not None]
                ax.plot([r["n_r"] for r in done], [r[key] for r in done], mk + ls, color=color, alpha=alpha,
                        mfc=color if fleet == "omni" else "white",
                        label=f"{label}, {'median' if key == 'rtf_median' else 'p95'}")  # fmt: skip
                if cut:
                    ax.plot([r["n_r"] for r in cut], [r[key] for r in cut], "^", mfc="none", color=color, ms=9)
            crowd = [r for r in cases if r["complete"] and r["crowded"]["step_median_ms"]]
            ax_c.plot([r["n_r"] for r in crowd], [r["crowded"]["step_median_ms"] for r in crowd], mk, color=color,
                      mfc=color if fleet == "omni" else "white")  # fmt: skip
            cut = [r for r in cases if not r["complete"] and r["crowded"]["step_median_ms"]]
            if cut:
                ax_c.plot([r["n_r"] for r in cut], [r["crowded"]["step_median_ms"] for r in cut], "^", mfc="none",
                          color=color, ms=9)  # fmt: skip
            fit = growth_fit(recs, fleet, method)
            if fit is not None:
                n = np.geomspace(min(fit["robots"]), max(fit["robots"]), 20)
                ax_c.plot(n, np.exp(fit["intercept"]) * n ** fit["slope"], "-", color=color, lw=1,
                          label=f"{fleet}, {method}: fitted slope {fit['slope']:.2f}")  # fmt: skip
    if not decoupled.empty:
        ax.plot(
            decoupled.index, decoupled["rtf_median"], "D-", color="0.4", label="Fig. 7 coverage (decoupled), median"
        )
        ax.plot(decoupled.index, decoupled["rtf_p95"], "D:", color="0.4", mfc="white", label="Fig. 7 coverage, p95")
    base = sorted((r for r in recs if r["fleet"] == "omni" and r["method"] == "hierarchical" and r["complete"]),
                  key=lambda r: r["n_r"])  # fmt: skip
    all_n = [r["n_r"] for r in recs] + list(decoupled.index)
    if base and all_n:
        n0, y0 = base[0]["n_r"], base[0]["rtf_median"]
        n = np.geomspace(min(all_n), max(all_n), 20)
        ax.plot(n, y0 * (n / n0) ** 2, "--", color="k", lw=0.8, label="paper: cost ~ N^2 (through omni, smallest N)")
        c0 = base[0]["crowded"]["step_median_ms"]
        if c0:
            ax_c.plot(n, c0 * (n / n0) ** 2, "--", color="k", lw=0.8, label="N^2")
            ax_c.plot(n, c0 * (n / n0), "-.", color="0.5", lw=0.8, label="N (linear)")
    ax.axhline(1.0, color="k", lw=1)
    ax.annotate("real time (RTF = 1)", xy=(0.01, 1.0), xycoords=("axes fraction", "data"), fontsize=8, va="bottom")
    _loglog(ax)
    ax.set_ylabel("real-time factor at 20 Hz (step time / 0.05 s)")
    ax.set_title("coupled swap against decoupled coverage (triangles: over budget)", fontsize=10)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    _loglog(ax_c)
    ax_c.set_ylabel("median step time in the crowded phase [ms]")
    ax_c.set_title("crowded phase (open: mixed; triangles: over budget, not fitted)", fontsize=10)
    ax_c.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    fig.tight_layout()
    return fig


def _shade_crowded(ax, times: np.ndarray, crowded: np.ndarray, label: bool) -> None:
    edges = np.flatnonzero(np.diff(np.r_[0, crowded.astype(int), 0]))
    dt = times[1] - times[0] if times.size > 1 else 0.05
    for k, (a, b) in enumerate(zip(edges[::2], edges[1::2])):
        ax.axvspan(times[a], times[b - 1] + dt, color="0.85", lw=0, label="crowded phase" if label and k == 0 else None)


def plot_steps_over_run(bench: SwapBench, cases: Sequence[tuple[int, str, str]]):
    """Step time (top) and collision rows, kept by the reach bound and of all pairs (bottom), over each run.

    Args:
        cases: ``(n_r, fleet, method)`` of the runs to draw (their per-step arrays must be recorded).
    """
    fig, (ax_t, ax_r) = plt.subplots(2, 1, figsize=(10.0, 6.2), sharex=True)
    for k, (n_r, fleet, method) in enumerate(cases):
        rec = bench.record(n_r, fleet, method)
        a = bench.steps[rec["case_id"]]
        t = rec["dt"] * np.arange(a["step_s"].size)
        color = f"C{k}"
        label = f"{fleet} N = {n_r}, {method}"
        if k == 0:
            for ax in (ax_t, ax_r):
                _shade_crowded(ax, t, crowded_mask(a["centre_fraction"]), label=ax is ax_t)
        ax_t.plot(t, 1e3 * a["step_s"], "-", color=color, lw=0.9, label=label)
        ax_r.plot(t, a["rows_kept"], "-", color=color, lw=1.2, label=f"{label}: kept by the bound")
        ax_r.plot(t, a["rows_all"], "--", color=color, lw=0.9, label=f"{label}: all pairs")
    ax_t.axhline(1e3 * 0.05, color="k", lw=1)
    ax_t.annotate("real time (50 ms)", xy=(0.005, 50.0), xycoords=("axes fraction", "data"), fontsize=8, va="bottom")
    ax_t.set_yscale("log")
    ax_t.set_ylabel("step time [ms]")
    ax_t.grid(alpha=0.3, which="both")
    ax_t.legend(fontsize=7, loc="upper right")
    ax_t.set_title("shaded: crowded phase of the first run listed", fontsize=10)
    ax_r.set_yscale("log")
    ax_r.set_ylabel("collision rows per step")
    ax_r.set_xlabel("time [s]")
    ax_r.grid(alpha=0.3, which="both")
    ax_r.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


def plot_min_distance(series: dict[str, tuple[np.ndarray, np.ndarray]], safety_distance_m: float = 0.5, ax=None):
    """The smallest pair distance of the plant over time, one line per label; ``d_s`` dashed.

    Args:
        series: label -> ``(times, distances)`` (:func:`min_distance_series`).
    """
    if ax is None:
        fig, ax = plt.subplots(figsize=(8.0, 3.6))
    else:
        fig = ax.figure
    for k, (label, (t, d)) in enumerate(series.items()):
        color = _METHOD_COLORS.get(label.split(",")[0].strip(), f"C{k}")
        ax.plot(t, d, "-", color=color, lw=1.3, label=f"{label}: lowest {np.min(d):.3f} m")
    ax.axhline(safety_distance_m, color="k", ls="--", lw=1, label=f"d_s = {safety_distance_m:g} m")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("smallest pair distance [m]")
    ax.set_ylim(0.0, None)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def swap_animation(result, every: int = 4, dpi: int = 66, trail: int | None = 12):
    """The swap animated: robots, their goals (crosses) and keep-out discs of radius ``d_s / 2``."""
    from matplotlib.patches import Circle

    sim = result.sim
    goals = np.asarray(result.extras["goals"])
    d_s = result.parameters.safety_distance_m
    colors = robot_colors(goals.shape[0])
    P = sim.positions
    R = result.extras["radius_m"]
    lim = R + 1.0

    def background(ax):
        ax.scatter(goals[:, 0], goals[:, 1], marker="x", c=colors, s=30, lw=1.2, zorder=1)
        ax.add_patch(Circle((0, 0), R, fill=False, ls=":", lw=0.8, color="0.5"))

    def overlay(ax, k):
        out = []
        for i, c in enumerate(colors):
            disc = Circle(P[k, i], d_s / 2, color=c, alpha=0.25, lw=0)
            ax.add_patch(disc)
            out.append(disc)
        return out

    n = goals.shape[0]

    def title(t):
        return f"circle swap, N = {n}, {result.options['method']}: t = {t:.1f} s"

    return animate_fleet(sim, every=every, background=background, overlay=overlay, title=title,
                         extent=(-lim, lim, -lim, lim), trail=trail, dpi=dpi, colors=colors)  # fmt: skip


def make(out: Path) -> list[Path]:
    """The scaling and step figures from the committed records, the distance figure from live 12-robot swaps."""
    out = Path(out)
    paths: list[Path] = []
    if not (BENCH_DIR / "rtf_swap.json").exists():
        return paths
    bench = load_swap_bench()
    fig = plot_scaling(bench)
    paths += save_figure(fig, out / "coupled_scaling")
    plt.close(fig)
    cases = [(r["n_r"], r["fleet"], r["method"]) for r in bench.records if r["method"] == "hierarchical"
             and r["fleet"] == "omni" and r["case_id"] in bench.steps]  # fmt: skip
    if cases:
        fig = plot_steps_over_run(bench, sorted(cases, reverse=True))
        paths += save_figure(fig, out / "coupled_steps_rows")
        plt.close(fig)
    paths += write_table(scaling_frame(bench.records).reset_index().to_dict("records"), out / "coupled_scaling")
    runs = run_swaps(12)
    fig = plot_min_distance({f"{m}, N = 12 omni": min_distance_series(r.sim) for m, r in runs.items()})
    paths += save_figure(fig, out / "coupled_min_distance")
    plt.close(fig)
    return paths
