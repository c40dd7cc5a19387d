"""What every figure module shares: axes, robot colours, deterministic files, tables, committed records.

:func:`save_figure` writes PNG and SVG with fixed metadata and :func:`write_table`
writes CSV and Markdown, so a second ``make figures`` gives identical files.
:func:`authors_bench` reads the committed records of ``bench authors``
(``bench/authors.json`` and ``bench/authors_trajectories.npz``), from which
chapters 3-7 overlay the authors' runs on ours. This module draws no figure itself.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

__all__ = [
    "BENCH_DIR",
    "AUTHORS_STYLE",
    "AuthorsBench",
    "authors_bench",
    "WHO_LABELS",
    "plot_paths_beside_authors",
    "plot_deviation_from_authors",
    "axes_or_new",
    "robot_colors",
    "save_figure",
    "write_table",
]

#: Where the committed benchmark results live (the repository's ``bench/``).
BENCH_DIR = Path(__file__).resolve().parents[2] / "bench"

#: How the authors' trajectories are drawn over ours.
AUTHORS_STYLE = {"color": "0.15", "ls": (0, (2, 2)), "lw": 1.2}


@dataclass
class AuthorsBench:
    """The committed records of ``python -m hompc bench authors`` and their trajectories.

    Attributes:
        records: the JSON records (one per authors' case and hompc formulation).
        trajectories: name -> (T+1, n_r, ns): ``authors__CASE``, ``hompc_paper__CASE``,
            ``hompc_authors__CASE``, ``hompc_authors_replayed__CASE``.
    """

    records: list[dict]
    trajectories: dict[str, np.ndarray]

    def record(self, case: str, formulation: str = "authors") -> dict:
        """The record of an authors' case (``a2-hierarchical``, ...) and a hompc formulation."""
        for r in self.records:
            if r["authors_case"] == case and r["formulation"] == formulation:
                return r
        raise KeyError(f"no record for case {case!r}, formulation {formulation!r}")

    def trajectory(self, case: str, who: str = "authors") -> np.ndarray:
        """(T+1, n_r, ns) of ``who`` = ``authors``, ``hompc_paper``, ``hompc_authors`` or ``hompc_authors_replayed``."""
        return self.trajectories[f"{who}__{case}"]

    def dt(self, case: str) -> float:
        """The sample period of a case's trajectories [s]."""
        rec = next(r for r in self.records if r["authors_case"] == case)
        return float(rec.get("dt_s", 0.1))

    def deviation(self, case: str, who: str) -> np.ndarray:
        """(T+1,) largest distance over the robots between the authors' positions and ``who``'s, per sample."""
        A, H = self.trajectory(case), self.trajectory(case, who)
        return np.linalg.norm(A[:, :, :2] - H[:, :, :2], axis=2).max(axis=1)


#: Legend labels of the trajectories of ``bench authors``.
WHO_LABELS = {
    "authors": "authors' code",
    "hompc_paper": "hompc, paper formulation",
    "hompc_authors": "hompc, authors' formulation",
    "hompc_authors_replayed": "hompc, authors' formulation, their failed levels replayed",
}


def plot_paths_beside_authors(ax, bench: AuthorsBench, case: str, who: str, colors=None):
    """Every robot's path of ``who`` (solid) with the authors' (dashed) on ``ax``; circles mark the starts."""
    A, H = bench.trajectory(case), bench.trajectory(case, who)
    colors = colors or robot_colors(A.shape[1])
    for i in range(A.shape[1]):
        ax.plot(H[:, i, 0], H[:, i, 1], color=colors[i], lw=2.0, alpha=0.8)
        ax.plot(A[:, i, 0], A[:, i, 1], **AUTHORS_STYLE)
        ax.plot(*A[0, i, :2], "o", color=colors[i], mfc="white", ms=5)
        ax.plot(*A[-1, i, :2], "s", color="0.15", mfc="none", ms=6)
        ax.plot(*H[-1, i, :2], "o", color=colors[i], ms=5)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{WHO_LABELS.get(who, who)} (solid)\nand the authors' code (dashed)", fontsize=9)
    return ax


def plot_deviation_from_authors(ax, bench: AuthorsBench, case: str, whos=None):
    """Largest distance over the robots between each of ``whos`` and the authors' positions, per sample (log)."""
    whos = whos or [w for w in ("hompc_paper", "hompc_authors", "hompc_authors_replayed")
                    if f"{w}__{case}" in bench.trajectories]  # fmt: skip
    dt = bench.dt(case)
    for who in whos:
        dev = bench.deviation(case, who)
        ax.semilogy(np.arange(dev.size) * dt, np.maximum(dev, 1e-12), label=WHO_LABELS.get(who, who))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("largest position gap [m] (floor 1e-12)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    return ax


def authors_bench(folder: str | Path | None = None) -> AuthorsBench | None:
    """The committed ``bench/authors.json`` and ``bench/authors_trajectories.npz``, or ``None`` if absent."""
    folder = Path(folder or BENCH_DIR)
    records, npz = folder / "authors.json", folder / "authors_trajectories.npz"
    if not (records.exists() and npz.exists()):
        return None
    with np.load(npz) as data:
        trajectories = {k: data[k] for k in data.files}
    return AuthorsBench(json.loads(records.read_text()), trajectories)


def axes_or_new(ax):
    """``ax``, or the axes of a new figure when ``ax`` is ``None``."""
    if ax is None:
        _, ax = plt.subplots()
    return ax


def robot_colors(n: int) -> list:
    """``n`` distinguishable colours, one per robot."""
    cmap = plt.get_cmap("tab10")
    return [cmap(i % 10) for i in range(n)]


def save_figure(fig, stem: str | Path) -> list[Path]:
    """Write ``fig`` to ``stem.png`` and ``stem.svg`` deterministically."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    with plt.rc_context({"svg.hashsalt": "hompc"}):
        for ext, meta in (("png", {"Software": None}), ("svg", {"Date": None, "Creator": None})):
            path = stem.with_suffix("." + ext)
            fig.savefig(path, dpi=120, metadata=meta, bbox_inches="tight")
            out.append(path)
    return out


def write_table(rows: list[dict], stem: Path) -> list[Path]:
    """Write ``rows`` (same keys) as ``stem.csv`` and ``stem.md``; floats with 4 significant digits."""
    import pandas as pd

    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    df = pd.DataFrame(rows)
    csv = stem.with_suffix(".csv")
    df.to_csv(csv, index=False, float_format="%.6g", lineterminator="\n")
    md = stem.with_suffix(".md")
    md.write_text(df.to_markdown(index=False, floatfmt=".4g") + "\n")
    return [csv, md]
