"""What every figure module shares: axes, robot colours, deterministic files, tables.

:func:`save_figure` writes PNG and SVG with fixed metadata and :func:`write_table`
writes CSV and Markdown, so a second ``make figures`` gives identical files.
This module draws no figure itself.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

__all__ = ["axes_or_new", "robot_colors", "save_figure", "write_table"]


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
