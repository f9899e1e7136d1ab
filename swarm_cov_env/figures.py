"""The thesis's figures from recorded episodes (matplotlib, imported lazily; Agg backend).

- :func:`trajectory_panels`: the four-panel figures 3.1, 3.11 and 4.3 (step 1, 10, 50, final).
- :func:`speed_plot`: Figure 3.12, the speed of one agent over time.
- :func:`start_positions_plot`: Figure 3.10, the Monte Carlo start positions.
- :func:`animation`: a GIF of an episode, written with Pillow (no ffmpeg needed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarm_cov_env.render import draw_world, swarm_color

__all__ = ["trajectory_panels", "speed_plot", "start_positions_plot", "animation", "PANEL_STEPS"]

PANEL_STEPS = (1, 10, 50, None)  # None: the last step ("after convergence")


def _figure(*args, **kwargs):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(*args, **kwargs)
    FigureCanvasAgg(fig)
    return fig


def trajectory_panels(result, path, *, steps=PANEL_STEPS, wind=None, title: str | None = None):
    """Four panels of positions and travelled trajectories, as in Figures 3.1, 3.11 and 4.3.

    Args:
        result: an :class:`~swarm_cov_env.experiments.EpisodeResult`.
        path: output image file.
        steps: the steps shown (``None``: the final one).
        wind: optional callable ``f(points) -> (m, 2)`` drawn as arrows.
    """
    fig = _figure(figsize=(11, 11), dpi=110)
    last = len(result.trajectory) - 1
    labels = "abcd"
    names = [f"S{j + 1}" for j in range(int(result.swarm_ids.max()) + 1)]
    for k, step in enumerate(steps):
        s = last if step is None else min(step, last)
        ax = fig.add_subplot(2, 2, k + 1)
        costs = ", ".join(f"H{j + 1}={c:.2f}" for j, c in enumerate(_costs_at(result, s)))
        draw_world(
            ax, result.area, result.trajectory[s], result.radii, result.swarm_ids,
            cells=True, trails=result.trajectory[: s + 1], wind=wind,
            title=f"({labels[k]}) {'final, ' if step is None else ''}step {s}",
            text=costs, swarm_names=names,
        )
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    return Path(path)


def _costs_at(result, s):
    return result.coverage_costs[min(s, len(result.coverage_costs) - 1)]


def speed_plot(result, path, agent: str | int = "swarm0_1", *, dt: float = 0.01, title: str | None = None):
    """Speed of one agent over time (Figure 3.12: the agent starting at (2, 1.5), ``swarm0_1``)."""
    i = result.agents.index(agent) if isinstance(agent, str) else int(agent)
    fig = _figure(figsize=(7, 4), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    t = np.arange(1, len(result.speeds) + 1) * dt
    ax.plot(t, result.speeds[:, i], color=swarm_color(result.swarm_ids[i]))
    ax.set_xlabel("time")
    ax.set_ylabel("speed")
    x0, y0 = result.trajectory[0, i]
    ax.set_title(title or f"speed of {result.agents[i]} (start ({x0:.3g}, {y0:.3g}))")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    return Path(path)


def start_positions_plot(area, starts, swarm_ids, path, *, regions=None, title: str | None = None):
    """All Monte Carlo start positions (Figure 3.10).

    Args:
        area: (k, 2); starts: (R, n, 2) start positions of R repetitions; swarm_ids: (n,).
        regions: optional per-swarm start polygons, outlined.
    """
    from matplotlib.patches import Polygon

    starts = np.asarray(starts, float)
    fig = _figure(figsize=(6, 6), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    area = np.asarray(area, float)
    ax.add_patch(Polygon(area, closed=True, fill=False, edgecolor="black", linewidth=1.5))
    for j in range(int(np.max(swarm_ids)) + 1):
        pts = starts[:, np.asarray(swarm_ids) == j].reshape(-1, 2)
        ax.plot(pts[:, 0], pts[:, 1], ".", color=swarm_color(j), markersize=4, label=f"S{j + 1} starts")
        if regions is not None:
            ax.add_patch(Polygon(np.asarray(regions[j]), closed=True, fill=False, edgecolor=swarm_color(j), linestyle="--"))
    ax.set_aspect("equal")
    ax.set_xlim(area[:, 0].min() - 0.5, area[:, 0].max() + 0.5)
    ax.set_ylim(area[:, 1].min() - 0.5, area[:, 1].max() + 0.5)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or f"start positions of {len(starts)} repetitions")
    fig.tight_layout()
    fig.savefig(path)
    return Path(path)


def animation(result, path, *, frames: int = 60, fps: int = 15, wind=None):
    """A GIF of the episode (Pillow writer), ``frames`` evenly spaced steps."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig = _figure(figsize=(5, 5), dpi=80)
    ax = fig.add_subplot(1, 1, 1)
    last = len(result.trajectory) - 1
    picks = np.unique(np.linspace(0, last, min(frames, last + 1)).round().astype(int))
    names = [f"S{j + 1}" for j in range(int(result.swarm_ids.max()) + 1)]

    def draw(s):
        ax.clear()
        draw_world(ax, result.area, result.trajectory[s], result.radii, result.swarm_ids,
                   trails=result.trajectory[: s + 1], wind=wind, text=f"step {s}", swarm_names=names)

    anim = FuncAnimation(fig, draw, frames=list(picks), interval=1000 / fps)
    anim.save(str(path), writer=PillowWriter(fps=fps))
    return Path(path)
