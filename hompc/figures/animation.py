"""Animations of closed-loop runs for chapters 3-6 of the book (no figure of the paper): HTML5, embedded, offline.

:func:`animate_fleet` draws a :class:`~hompc.sim.SimulationResult` frame by
frame: robots (unicycles as arrows, omnidirectional robots as dots), their
trails, an optional static background (goals, obstacles, areas) and an optional
per-frame overlay (Voronoi cells, the current priorities...). :func:`to_html`
turns the animation into a self-contained ``<script>`` player that works in
the offline book; :func:`save_gif` writes a GIF file.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib import animation

from hompc.sim import SimulationResult

__all__ = ["animate_fleet", "to_html", "save_gif"]


def animate_fleet(
    sim: SimulationResult,
    *,
    every: int = 4,
    background: Callable | None = None,
    overlay: Callable | None = None,
    title: Callable[[float], str] | None = None,
    extent: tuple[float, float, float, float] | None = None,
    trail: int | None = 40,
    figsize: tuple[float, float] = (5.5, 5.0),
    dpi: int = 72,
    colors=None,
) -> animation.FuncAnimation:
    """Animate the robots of ``sim``.

    Args:
        sim: the run.
        every: draw every ``every``-th control step (frames at ``every * dt``).
        background: ``background(ax)`` draws what does not move (called once).
        overlay: ``overlay(ax, k)`` draws what changes at step ``k`` and returns
            the list of artists it created (they are removed before the next frame).
        title: ``title(t)`` gives the frame title at time ``t`` [s].
        extent: ``(xmin, xmax, ymin, ymax)``; default: the trajectories plus a margin.
        trail: how many past samples of each trail to show (``None``: all).
        figsize, dpi: size of each frame.
        colors: one matplotlib colour per robot.
    """
    P = sim.positions
    n_r = P.shape[1]
    colors = colors or [plt.get_cmap("tab10")(i % 10) for i in range(n_r)]
    fig, ax = plt.subplots(figsize=figsize, dpi=dpi)
    if extent is None:
        lo = np.nanmin(P, axis=(0, 1))
        hi = np.nanmax(P, axis=(0, 1))
        pad = 0.08 * max(hi - lo) + 0.5
        extent = (lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if background is not None:
        background(ax)
    trails = [ax.plot([], [], "-", color=c, lw=1.2, alpha=0.8)[0] for c in colors]
    heads = [ax.plot([], [], "o", color=c, ms=7, mec="k", mew=0.6)[0] for c in colors]
    span = max(extent[1] - extent[0], extent[3] - extent[2])
    headings = []
    for i, names in enumerate(sim.state_names):
        if "theta" in names:
            q = ax.quiver([0.0], [0.0], [1.0], [0.0], color=colors[i], scale=1.0 / (0.06 * span), scale_units="xy",
                          angles="xy", width=0.006)  # fmt: skip
            headings.append((i, names.index("theta"), q))
    stamp = ax.set_title("")
    frames = list(range(0, sim.times.size, max(1, int(every))))
    if frames[-1] != sim.times.size - 1:
        frames.append(sim.times.size - 1)
    extra: list = []

    def draw(k: int):
        for a in extra:
            a.remove()
        extra.clear()
        start = 0 if trail is None else max(0, k - trail * max(1, int(every)))
        for i in range(n_r):
            trails[i].set_data(P[start : k + 1, i, 0], P[start : k + 1, i, 1])
            heads[i].set_data([P[k, i, 0]], [P[k, i, 1]])
        for i, c, q in headings:
            th = sim.states[i][k, c]
            q.set_offsets([P[k, i]])
            q.set_UVC([np.cos(th)], [np.sin(th)])
        if overlay is not None:
            extra.extend(overlay(ax, min(k, sim.n_steps - 1)) or [])
        t = sim.times[k]
        stamp.set_text(title(t) if title else f"t = {t:.1f} s")
        return [*trails, *heads, stamp, *extra]

    anim = animation.FuncAnimation(fig, draw, frames=frames, interval=1000 * sim.dt * max(1, int(every)), blit=False)
    plt.close(fig)
    return anim


#: matplotlib's player draws its buttons with Font Awesome icons from a CDN; the offline book
#: replaces them with plain Unicode symbols and drops the remote stylesheet.
_ICONS = {
    "fa fa-play fa-flip-horizontal": "\u25c0",
    "fa fa-fast-backward": "\u23ee",
    "fa fa-fast-forward": "\u23ed",
    "fa fa-step-backward": "\u23f4\u23f8",
    "fa fa-step-forward": "\u23f8\u23f5",
    "fa fa-minus": "\u2212",
    "fa fa-pause": "\u23f8",
    "fa fa-play": "\u25b6",
    "fa fa-plus": "+",
}


def to_html(anim: animation.FuncAnimation, embed_limit_mb: float = 40.0) -> str:
    """The animation as a self-contained JavaScript player (frames embedded as PNG), nothing remote."""
    plt.rcParams["animation.embed_limit"] = embed_limit_mb
    html = anim.to_jshtml(default_mode="once")
    html = re.sub(r"<link[^>]*font-awesome[^>]*>", "", html, flags=re.S)
    for cls, symbol in _ICONS.items():
        html = re.sub(rf'<i class="{cls}"\s*>\s*</i>', symbol, html)
    remote = re.findall(r"(?:src|href)=[\"']https?://[^\"']+", html)
    if remote:  # a matplotlib update added another remote resource
        raise RuntimeError(f"animation player refers to remote resources: {remote}")
    return html


def save_gif(anim: animation.FuncAnimation, path: str | Path, fps: int | None = None) -> Path:
    """Write the animation as a GIF (Pillow writer)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fps = fps or max(1, round(1000.0 / anim._interval))
    anim.save(path, writer=animation.PillowWriter(fps=fps))
    return path
