"""The printed tables of the three commands (``tabulate``), from their records."""

from __future__ import annotations

import math
from collections.abc import Sequence

from hompc.bench.problems import MPC_RATE_HZ


def _range_text(pair) -> str:
    """``(3.3, 3.3)`` -> "3.3", ``(23, 28)`` -> "23-28", ``None`` -> "-"."""
    if not pair:
        return "-"
    low, high = pair
    return f"{low:g}" if low == high else f"{low:g}-{high:g}"


def _fmt(value, spec: str = ".3f", missing: str = "-") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return missing
    return format(value, spec)


def format_table2(records: Sequence[dict]) -> str:
    """Table II, paper and ours side by side (times in seconds, whole run)."""
    from tabulate import tabulate

    rows = []
    for r in records:
        rows.append(
            [
                r["label"],
                r["method"][:4],
                r["steps"],
                _fmt(r["paper_setup_s"]),
                _fmt(r["paper_solve_s"]),
                _fmt(r["setup_s"]),
                _fmt(r["solve_s"]),
                _fmt(r["total_s"]),
                _fmt(r["step_median_ms"], ".2f"),
                _fmt(r.get("target_run_s"), "g", ""),
                _fmt(r.get("paper_ratio_solve"), ".2f") if r["method"] == "hierarchical" else "",
                _fmt(r.get("ratio_solve"), ".2f") if r["method"] == "hierarchical" else "",
                _fmt(r.get("ratio_total"), ".2f") if r["method"] == "hierarchical" else "",
                r["status"],
            ]
        )
    head = [
        "scenario",
        "method",
        "steps",
        "paper setup",
        "paper solve",
        "setup",
        "solve",
        "setup+solve",
        "step ms (med)",
        "target",
        "paper h/w",
        "h/w solve",
        "h/w total",
        "status",
    ]
    note = (
        "times in s for the whole run (medians of repeats); setup = measured state -> QP matrices "
        "(the paper's setup left out the task matrices); step = one whole MPC step, measured state -> "
        "applied input (setup, solve and reading the input from the solution); "
        "h/w = hierarchical / weighted in the same run"
    )
    return tabulate(rows, head, tablefmt="simple", disable_numparse=True) + "\n" + note


def format_authors(records: Sequence[dict]) -> str:
    """``bench authors``: both implementations' whole runs and how far their trajectories are apart."""
    from tabulate import tabulate

    rows = []
    for r in records:
        replay = r.get("replay") or {}
        rows.append(
            [
                r["variant"],
                r["formulation"],
                _fmt(r.get("authors_wall_s"), ".3f"),
                _fmt(r.get("hompc_wall_s"), ".3f"),
                _fmt(r.get("ratio"), ".1f"),
                _fmt(r.get("max_position_deviation_m"), ".2g"),
                _fmt(r.get("final_position_deviation_m"), ".2g"),
                _fmt(replay.get("max_position_deviation_m"), ".2g", ""),
                r.get("authors_failed_level_qps", "-"),
            ]
        )
    head = ["case", "hompc formulation", "authors s", "hompc s", "ratio", "max dev m", "final dev m"]
    head += ["replayed max dev m", "authors failed QPs"]
    note = (
        "whole closed-loop runs in process, no plotting, medians of the timed runs after a warm-up; "
        "ratio = authors / hompc; deviation = largest distance between the two implementations' robot "
        "positions at the same sample (same initial states); replayed = hompc's authors formulation with "
        "the authors' failed levels (and those below) left out at the steps where their cascade ended"
    )
    return tabulate(rows, head, tablefmt="simple", disable_numparse=True) + "\n" + note


def format_rtf(records: Sequence[dict]) -> str:
    """Fig. 7 as a table: RTF per cell, peak memory, status."""
    from tabulate import tabulate

    rows = []
    for r in records:
        rtf = r.get("rtf")
        rtf_text = _fmt(rtf, ".3g")
        if r.get("rtf_is_lower_bound"):
            rtf_text = "> " + rtf_text
        rows.append(
            [
                r["n_r"],
                r["n_c"],
                r.get("n") or "-",
                rtf_text,
                "yes" if (rtf is not None and rtf < 1 and not r.get("rtf_is_lower_bound")) else "no",
                _fmt(1e3 * r["setup_median_s"] if r.get("setup_median_s") is not None else None, ".1f"),
                _fmt(1e3 * r["solve_median_s"] if r.get("solve_median_s") is not None else None, ".1f"),
                f"{r.get('steps', 0)}/{r.get('steps_planned', r.get('steps', 0))}",
                _fmt(r.get("peak_rss_mb"), ".0f"),
                _fmt(r.get("elapsed_s"), ".1f"),
                _range_text(r.get("authors_rtf")),
                r["status"],
            ]
        )
    head = ["n_r", "n_c", "n vars", "RTF", "real time", "setup ms", "solve ms", "steps", "peak MB", "cell s"]
    head += ["authors' RTF", "status"]
    note = (
        f"RTF = median step time x {MPC_RATE_HZ:g} Hz; '> x' = no timed step finished within the budget "
        "(lower bound from the step that was running)"
    )
    return tabulate(rows, head, tablefmt="simple", disable_numparse=True) + "\n" + note


def format_solvers(records: Sequence[dict]) -> str:
    """The solver comparison: time per hierarchy and per-level gap to cvxpy, per problem set."""
    from tabulate import tabulate

    rows = []
    for r in records:
        if r.get("backend") is None:
            rows.append(["-", r["problem_set"], "", "", "", "", "", "", r.get("status", "")])
            continue
        rows.append(
            [
                r["backend"],
                r["problem_set"],
                r["cases"],
                r["failures"],
                _fmt(r["median_ms"], ".3g"),
                _fmt(r["p90_ms"], ".3g"),
                _fmt(r["median_gap"], ".1e"),
                _fmt(r["max_gap"], ".1e"),
                _fmt(r.get("weighted_median_ms"), ".3g", ""),
                _fmt(r.get("weighted_max_gap"), ".1e", ""),
            ]
        )
    head = ["backend", "problems", "cases", "failed", "ms (med)", "ms (p90)", "gap med", "gap max"]
    head += ["weighted ms", "weighted gap"]
    note = (
        "gap = largest per-level residual difference to the cvxpy backend, relative to the solution scale "
        "(hompc.check.level_disagreement); time per hierarchy, best of repeats"
    )
    return tabulate(rows, head, tablefmt="simple", disable_numparse=True) + "\n" + note


def format_swap(records: Sequence[dict], growth: Sequence[dict] = (), targets: Sequence[dict] = ()) -> str:
    """``bench rtf --scenario circle-swap``: step percentiles over the run and the crowded phase, KPIs, status."""
    from tabulate import tabulate

    rows = []
    for r in records:
        c, rows_kept = r["crowded"], r["collision_rows"]
        lower = "> " if r.get("step_max_is_lower_bound") else ""
        rows.append(
            [
                r["fleet"],
                r["method"][:4],
                r["n_r"],
                f"{r['steps']}/{r.get('steps_planned') or '-'}",
                _fmt(r["step_median_ms"], ".1f"),
                _fmt(r["step_p95_ms"], ".1f"),
                lower + _fmt(r["step_max_ms"], ".0f"),
                _fmt(r["rtf_median"], ".3g"),
                _fmt(r["rtf_p95"], ".3g"),
                _fmt(c["step_median_ms"], ".1f"),
                _fmt(c["step_p95_ms"], ".1f"),
                c["steps"],
                f"{_fmt(rows_kept['kept_max'], 'd')}/{_fmt(rows_kept['all_pairs'], 'd')}",
                f"{_fmt(r['goals_reached'], 'd')}/{r['n_r']}",
                _fmt(r["min_inter_robot_distance_m"], ".3f"),
                {True: "yes", False: "NO", None: "-"}[r["priority"]["passed_every_step"]],
                _fmt(r["peak_rss_mb"], ".0f"),
                _fmt(r["elapsed_s"], ".0f"),
                _fmt((r.get("cpu_share") or {}).get("median"), ".2f"),
                r["status"],
            ]
        )
    head = ["fleet", "meth", "N", "steps", "med ms", "p95 ms", "max ms", "RTF med", "RTF p95"]
    head += [
        "crowd med",
        "crowd p95",
        "crowd n",
        "rows kept/all",
        "goals",
        "min d [m]",
        "prio",
        "MB",
        "case s",
        "cpu",
        "status",
    ]
    text = tabulate(rows, head, tablefmt="simple", disable_numparse=True)
    text += "\nRTF = step time / dt over every step of the run; cpu = median CPU share of the child over a step "
    text += "(1: a free core); crowd = " + (records[0]["crowded"]["definition"] if records else "the crowded phase")
    for g in growth:
        text += (
            f"\ngrowth, {g['fleet']} {g['method']}: crowded median ~ N^{g['slope']:.2f} "
            f"(N = {', '.join(map(str, g['robots']))})"
        )
    for t in targets:
        text += f"\ntarget {t['target']}: {t['note']}"
    return text
