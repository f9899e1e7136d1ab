"""The thesis's figures from recorded episodes (matplotlib, imported lazily; Agg backend).

- :class:`EpisodeRecorder`: an ``observer`` for :func:`~swarm_cov_env.tools.experiments.run_episode`
  that keeps each step's infos, cell centroids and uncertainty ellipses.
- :func:`step_series`: the per-step series a figure shows (H_j, the smallest clearance,
  collision onsets, shield interventions, fallbacks, repairs), extracted from the infos.
- :func:`trajectory_panels`: the four-panel figures 3.1, 3.11 and 4.3 (step 1, 10, 50, final).
- :func:`timeseries_plot`: H_j(t), the smallest pairwise clearance(t) and the shield's
  interventions(t) of one episode.
- :func:`speed_plot`: Figure 3.12, the speed of one agent over time.
- :func:`start_positions_plot`: Figure 3.10, the Monte Carlo start positions.
- :func:`montecarlo_plot`: the Monte Carlo starts and outcomes (collisions, final cost,
  settle time) as distributions.
- :func:`animation`: a GIF of an episode, written with Pillow (no ffmpeg needed).

Swarms are numbered from 0 as in the agent names (``swarm0_1``); the thesis's S1 is swarm 0.
Every figure is a bare Agg ``Figure`` (not registered with pyplot), freed when it is dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarm_cov_env.core.render import (
    area_figure,
    draw_side_panel,
    draw_world,
    nice_magnification,
    swarm_color,
    swarm_label,
)

__all__ = [
    "EpisodeRecorder",
    "StepSeries",
    "step_series",
    "clearance_linthresh",
    "trajectory_panels",
    "timeseries_plot",
    "speed_plot",
    "start_positions_plot",
    "montecarlo_plot",
    "animation",
    "PANEL_STEPS",
]

PANEL_STEPS = (1, 10, 50, None)  # None: the last step ("after convergence")
# The symlog clearance axis is linear within +-linthresh: one decade below the smallest
# positive clearance, kept within these bounds.
LINTHRESH_RANGE = (1e-12, 1e-3)


def _figure(*args, **kwargs):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(*args, **kwargs)
    FigureCanvasAgg(fig)
    return fig


@dataclass
class StepSeries:
    """Per-step series of one episode; row 0 is the reset, row k the state after step k.

    Attributes:
        coverage_cost: (T + 1, N) H_j (2.3) per swarm.
        min_clearance: (T + 1,) smallest pairwise clearance ``||x_A - x_B|| - r_A - r_B``
            (during the step, continuous check; at the reset: of the starts); +inf for one agent.
        collision_onsets: (T + 1,) contact onsets (2.20), each pair counted once.
        intervened, fallback, repaired, saturated: (T + 1,) agents whose shield report says so
            (zeros without a shield, and at the reset).
        shielded: whether any step carried a shield report.
        collision_points: (m, 2) where the agents of each onset were at the end of its step
            (both agents of a pair), and ``collision_steps`` (m,) the steps.
    """

    coverage_cost: np.ndarray
    min_clearance: np.ndarray
    collision_onsets: np.ndarray
    intervened: np.ndarray
    fallback: np.ndarray
    repaired: np.ndarray
    saturated: np.ndarray
    shielded: bool
    collision_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    collision_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, int))

    @property
    def steps(self) -> np.ndarray:
        return np.arange(len(self.min_clearance))


def step_series(infos_per_step, agents, swarm_ids) -> StepSeries:
    """The series of :class:`StepSeries` from the infos of the reset and of every step.

    Args:
        infos_per_step: a sequence of T + 1 info dicts ``{agent: info}`` as the env (and
            :class:`~swarm_cov_env.wrappers.OrcaShield`) return them: the reset's, then each
            step's. Reads ``coverage_cost``, ``min_separation``, ``collision_onsets``,
            ``position`` and, where present, ``shield`` (``intervened``, ``fallback``,
            ``repaired``, ``saturated``).
        agents: the agent names, in ``swarm_ids`` order; swarm_ids: (n,) int.
    """
    swarm_ids = np.asarray(swarm_ids, int)
    agents = list(agents)
    if len(agents) != len(swarm_ids):
        raise ValueError(f"agents and swarm_ids must have the same length, got {len(agents)} and {len(swarm_ids)}")
    if not len(infos_per_step):
        raise ValueError("infos_per_step is empty; expected the reset's infos and each step's")
    n_swarms = int(swarm_ids.max()) + 1
    first = [agents[int(np.flatnonzero(swarm_ids == j)[0])] for j in range(n_swarms)]
    T1 = len(infos_per_step)
    cost = np.empty((T1, n_swarms))
    clearance = np.full(T1, np.inf)
    onsets = np.zeros(T1, int)
    counts = {key: np.zeros(T1, int) for key in ("intervened", "fallback", "repaired", "saturated")}
    shielded = False
    points, point_steps = [], []
    for t, infos in enumerate(infos_per_step):
        missing = [a for a in agents if a not in infos]
        if missing:
            raise ValueError(f"infos of row {t} lack agent(s) {missing}")
        cost[t] = [infos[a]["coverage_cost"] for a in first]
        clearance[t] = min(float(infos[a]["min_separation"]) for a in agents)
        per_agent = [int(infos[a].get("collision_onsets", 0)) for a in agents]
        onsets[t] = sum(per_agent) // 2  # every pair onset is counted by both of its agents
        for a, k in zip(agents, per_agent):
            if k:
                points.append(infos[a]["position"])
                point_steps.append(t)
        for a in agents:
            report = infos[a].get("shield")
            if report is None:
                continue
            shielded = True
            for key, series in counts.items():
                series[t] += bool(report.get(key, False))
    return StepSeries(
        coverage_cost=cost, min_clearance=clearance, collision_onsets=onsets, shielded=shielded,
        collision_points=np.asarray(points, float).reshape(-1, 2), collision_steps=np.asarray(point_steps, int),
        **counts,
    )


class EpisodeRecorder:
    """An ``observer`` for :func:`~swarm_cov_env.tools.experiments.run_episode`: keeps what the figures
    need and the episode result does not carry.

    ``recorder = EpisodeRecorder(); result = run_episode(config, observer=recorder)``; then
    :meth:`series`, ``recorder.centroids`` ((T + 1, n, 2) cell centroids CM_V) and
    ``recorder.ellipses`` ((T + 1, n, 2, 2) wind-error shape matrices S, or None in calm air).
    """

    def __init__(self):
        self.infos: list[dict] = []
        self._centroids: list[np.ndarray] = []
        self._ellipses: list[np.ndarray] = []
        self.agents: list[str] | None = None
        self.swarm_ids: np.ndarray | None = None
        self.dt: float | None = None
        self.calm = True

    def __call__(self, env, infos) -> None:
        base = env.unwrapped
        if self.agents is None:
            self.agents = list(base.possible_agents)
            self.swarm_ids = np.asarray(base.swarm_ids).copy()
            self.calm = bool(base.world.is_calm)
            self.dt = float(base.dt)
        self.infos.append(infos)
        self._centroids.append(np.array(base.cell_centroids, float))
        if not self.calm:
            self._ellipses.append(np.array(base.uncertainty, float))

    @property
    def centroids(self) -> np.ndarray:
        return np.asarray(self._centroids)

    @property
    def ellipses(self) -> np.ndarray | None:
        return None if self.calm else np.asarray(self._ellipses)

    def series(self) -> StepSeries:
        if self.agents is None:
            raise ValueError("nothing recorded: pass the recorder as run_episode(..., observer=recorder)")
        return step_series(self.infos, self.agents, self.swarm_ids)


def _names(swarm_ids) -> list[str]:
    return [swarm_label(j) for j in range(int(np.max(swarm_ids)) + 1)]


def _costs_text(costs, names, sep=", ") -> str:
    return sep.join(f"H {name} = {c:.2f}" for name, c in zip(names, costs))


def _recorded(recording, s: int, what: str):
    if recording is None:
        return None
    rows = getattr(recording, what)
    return None if rows is None else rows[min(s, len(rows) - 1)]


def _collisions_until(series: StepSeries | None, s: int):
    """The collision marks up to step s: always in an unshielded run (none is news too), in a
    shielded one only when it had collisions."""
    if series is None or (series.shielded and not len(series.collision_points)):
        return None
    return series.collision_points[series.collision_steps <= s]


def _ellipse_settings(recording, ellipses: bool | None, radii):
    """(draw them?, magnification) for a recording: drawn by default in the wind."""
    available = recording is not None and recording.ellipses is not None
    if ellipses and not available:
        raise ValueError("ellipses=True needs a recording of a run in the wind (EpisodeRecorder)")
    show = available if ellipses is None else bool(ellipses)
    return show, (nice_magnification(recording.ellipses, radii) if show else None)


def trajectory_panels(result, path, *, steps=PANEL_STEPS, wind=None, title: str | None = None, recording=None,
                      ellipses: bool | None = None):
    """Four panels of positions and travelled trajectories, as in Figures 3.1, 3.11 and 4.3.

    Args:
        result: an :class:`~swarm_cov_env.tools.experiments.EpisodeResult`.
        path: output image file.
        steps: the steps shown (``None``: the final one).
        wind: optional callable ``f(points) -> (m, 2)`` drawn as arrows.
        recording: the :class:`EpisodeRecorder` of the run: adds the cell centroids, the
            collisions so far and (in the wind) the uncertainty ellipses.
        ellipses: draw the uncertainty ellipses (default: when the recording has them).
    """
    series = recording.series() if recording is not None else None
    show_ellipses, scale = _ellipse_settings(recording, ellipses, result.radii)
    rows, cols = (2, 2) if len(steps) == 4 else (1, len(steps))
    fig, axes, side = area_figure(result.area, rows=rows, cols=cols, panel_in=4.6, title_lines=2,
                                  suptitle=bool(title), dpi=110)
    last = len(result.trajectory) - 1
    names = _names(result.swarm_ids)
    marks = None
    for k, (ax, step) in enumerate(zip(axes, steps)):
        s = last if step is None else min(step, last)
        marks = draw_world(
            ax, result.area, result.trajectory[s], result.radii, result.swarm_ids,
            cells=True, trails=result.trajectory[: s + 1], wind=wind,
            centroids=_recorded(recording, s, "centroids"),
            ellipses=_recorded(recording, s, "ellipses") if show_ellipses else None, ellipse_scale=scale,
            collisions=_collisions_until(series, s),
            title=f"({'abcdefgh'[k]}) {'final, ' if step is None else ''}step {s}",
            text=_costs_text(_costs_at(result, s), names), swarm_names=names,
        )
    draw_side_panel(side, marks, _episode_text(result))
    if title:
        fig.suptitle(title)
    fig.savefig(path)
    return Path(path)


def _episode_text(result) -> str:
    m = result.metrics
    lines = [f"{result.scenario}", "shielded" if result.shielded else "no shield",
             f"collisions {m.get('collisions', 0)}", f"min clearance {m.get('min_separation', math.nan):.3e}"]
    if result.shielded:
        lines.append(f"fallback steps {result.shield_metrics.get('fallback_steps', 0)}")
    return "\n".join(lines)


def _costs_at(result, s):
    return result.coverage_costs[min(s, len(result.coverage_costs) - 1)]


def clearance_linthresh(clearances) -> float:
    """The linear range of the symlog clearance axis: one decade below the smallest positive
    clearance (so every positive clearance lies on the log part), within LINTHRESH_RANGE."""
    c = np.asarray(clearances, float)
    positive = c[np.isfinite(c) & (c > 0)]
    if not len(positive):
        return LINTHRESH_RANGE[1]
    decade = 10.0 ** (math.floor(math.log10(float(positive.min()))) - 1)
    return float(min(max(decade, LINTHRESH_RANGE[0]), LINTHRESH_RANGE[1]))


def _symlog_ticks(bottom: float, top: float, linthresh: float, most: int = 5) -> list[float]:
    """0 and at most ``most`` decades on each side of it, evenly spaced, within [bottom, top]."""
    ticks = [0.0]
    for sign, end in ((1.0, top), (-1.0, -bottom)):
        if end <= linthresh:
            continue
        first, last = math.ceil(math.log10(linthresh)), math.floor(math.log10(end))
        stride = max(1, math.ceil((last - first + 1) / most))
        ticks += [sign * 10.0**e for e in range(last, first - 1, -stride)]
    return sorted(ticks)


def timeseries_plot(series: StepSeries, path, *, dt: float, title: str | None = None, swarm_names=None):
    """Three panels over time t = step x dt: H_j(t) per swarm; the smallest pairwise clearance
    on a symlog axis with the contact line (clearance 0) and the collision onsets; the shield's
    interventions per step with its fallbacks and repairs marked.

    Non-positive clearances (overlap) are drawn honestly: the clearance axis is symlog, linear
    within +-:func:`clearance_linthresh` around 0, as its label says.
    """
    t = series.steps * float(dt)
    n_swarms = series.coverage_cost.shape[1]
    names = swarm_names or [swarm_label(j) for j in range(n_swarms)]
    fig = _figure(figsize=(8.5, 8.0), dpi=110)
    ax_cost, ax_clear, ax_shield = fig.subplots(3, 1, sharex=True)

    for j in range(n_swarms):
        ax_cost.plot(t, series.coverage_cost[:, j], color=swarm_color(j), label=f"H {names[j]}")
    ax_cost.set_ylabel("coverage cost H_j (2.3)")
    ax_cost.legend(loc="upper right", fontsize=8)
    ax_cost.grid(alpha=0.3)

    c = series.min_clearance
    finite = np.isfinite(c)
    linthresh = clearance_linthresh(c)
    ax_clear.plot(t[finite], c[finite], color="0.2", linewidth=1.0, label="smallest pairwise clearance")
    ax_clear.axhline(0.0, color="#d62728", linestyle="--", linewidth=1.0, label="contact (clearance 0)")
    ax_clear.set_yscale("symlog", linthresh=linthresh)
    low = float(np.min(c[finite])) if finite.any() else 0.0
    high = float(np.max(c[finite])) if finite.any() else 1.0
    bottom = 1.5 * low if low < -linthresh else -linthresh
    top = 2.0 * high if high > linthresh else 10.0 * linthresh
    if low <= 0.0:
        ax_clear.axhspan(bottom, 0.0, color="#d62728", alpha=0.08, label="overlap (clearance < 0)")
    ax_clear.set_ylim(bottom, top)
    ax_clear.set_yticks(_symlog_ticks(bottom, top, linthresh))
    onset = series.collision_onsets > 0
    if onset.any():
        ax_clear.plot(t[onset], np.zeros(int(onset.sum())), "*", color="black", markeredgecolor="yellow", markersize=10,
                      label=f"collision onsets ({int(series.collision_onsets.sum())})")
    ax_clear.set_ylabel(f"min clearance\n(symlog, linear within ±{linthresh:.0e})")
    ax_clear.legend(loc="best", fontsize=8)
    ax_clear.grid(alpha=0.3, which="both")

    if series.shielded:
        ax_shield.step(t, series.intervened, where="post", color="0.2", linewidth=1.0, label="agents intervened")
        for key, marker, color, label in (("fallback", "v", "#d62728", "fallback (no guarantee)"),
                                          ("repaired", "^", "#ff7f0e", "joint repair"),
                                          ("saturated", "s", "#9467bd", "saturated")):
            counts = getattr(series, key)
            hit = counts > 0
            if hit.any():
                ax_shield.plot(t[hit], counts[hit], marker, color=color, markersize=6, linestyle="",
                               label=f"{label}: {int(counts.sum())} agent-steps")
        ax_shield.set_ylim(-0.3, max(1, int(series.intervened.max())) + 0.8)
        ax_shield.text(0.01, 0.92, f"fallback {int(series.fallback.sum())}, repaired {int(series.repaired.sum())} agent-steps",
                       transform=ax_shield.transAxes, fontsize=8, va="top")
        ax_shield.legend(loc="best", fontsize=8)
    else:
        ax_shield.text(0.5, 0.5, "no shield: no interventions", transform=ax_shield.transAxes, ha="center",
                       va="center", color="0.4")
    ax_shield.set_ylabel("shield: agents\nintervened per step")
    ax_shield.set_xlabel("time t")
    ax_shield.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    return Path(path)


def speed_plot(result, path, agent: str | int = "swarm0_1", *, dt: float = 0.01, title: str | None = None):
    """Speed of one agent over time (Figure 3.12: the agent starting at (2, 1.5), ``swarm0_1``)."""
    i = result.agents.index(agent) if isinstance(agent, str) else int(agent)
    fig = _figure(figsize=(7, 4), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    t = np.arange(1, len(result.speeds) + 1) * dt
    ax.plot(t, result.speeds[:, i], color=swarm_color(result.swarm_ids[i]))
    ax.set_xlabel("time t")
    ax.set_ylabel("ground speed")
    x0, y0 = result.trajectory[0, i]
    ax.set_title(title or f"speed of {result.agents[i]} ({swarm_label(int(result.swarm_ids[i]))}, "
                          f"start ({x0:.3g}, {y0:.3g}))")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    return Path(path)


def _draw_starts(ax, area, starts, swarm_ids, regions=None, highlight=None):
    from matplotlib.patches import Polygon

    area = np.asarray(area, float)
    swarm_ids = np.asarray(swarm_ids)
    ax.add_patch(Polygon(area, closed=True, fill=False, edgecolor="black", linewidth=1.5))
    for j in range(int(np.max(swarm_ids)) + 1):
        pts = starts[:, swarm_ids == j].reshape(-1, 2)
        ax.plot(pts[:, 0], pts[:, 1], ".", color=swarm_color(j), markersize=4, label=f"{swarm_label(j)} starts")
        if regions is not None:
            ax.add_patch(Polygon(np.asarray(regions[j]), closed=True, fill=False, edgecolor=swarm_color(j),
                                 linestyle="--", label=f"{swarm_label(j)} start region"))
    if highlight is not None and highlight.any():
        pts = starts[highlight].reshape(-1, 2)
        ax.plot(pts[:, 0], pts[:, 1], "o", markerfacecolor="none", markeredgecolor="black", markersize=5,
                markeredgewidth=0.6, label=f"starts of the {int(highlight.sum())} colliding episodes")
    ax.set_aspect("equal")
    ax.set_xlim(area[:, 0].min() - 0.5, area[:, 0].max() + 0.5)
    ax.set_ylim(area[:, 1].min() - 0.5, area[:, 1].max() + 0.5)
    ax.set_xlabel("x")
    ax.set_ylabel("y")


def start_positions_plot(area, starts, swarm_ids, path, *, regions=None, title: str | None = None):
    """All Monte Carlo start positions (Figure 3.10).

    Args:
        area: (k, 2); starts: (R, n, 2) start positions of R repetitions; swarm_ids: (n,).
        regions: optional per-swarm start polygons, outlined.
    """
    starts = np.asarray(starts, float)
    fig = _figure(figsize=(6, 6), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    _draw_starts(ax, area, starts, swarm_ids, regions)
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.1), fontsize=8, ncol=2, frameon=False)
    ax.set_title(title or f"start positions of {len(starts)} repetitions")
    fig.tight_layout()
    fig.savefig(path)
    return Path(path)


def montecarlo_plot(report: dict, area, swarm_ids, path, *, regions=None, dt: float | None = None,
                    title: str | None = None):
    """The Monte Carlo starts and outcomes: collisions per episode, final coverage cost per
    swarm and settle time, as distributions over the repetitions.

    Args:
        report: what :func:`~swarm_cov_env.tools.experiments.monte_carlo` returns (its ``per_rep``
            rows with ``start_positions``, ``collisions``, ``final_coverage_cost``,
            ``steps_to_settle``).
        area: (k, 2); swarm_ids: (n,); regions: optional per-swarm start polygons.
        dt: the step, to give settle times in time units too.
    """
    from matplotlib.ticker import MaxNLocator

    rows = report["per_rep"]
    if not rows:
        raise ValueError("report has no per_rep rows")
    starts = np.array([row["start_positions"] for row in rows], float)
    collisions = np.array([row["collisions"] for row in rows], int)
    costs = np.array([row["final_coverage_cost"] for row in rows], float)
    settle = [row["steps_to_settle"] for row in rows]
    fig = _figure(figsize=(12, 9.5), dpi=100)
    grid = fig.add_gridspec(2, 2)
    ax = fig.add_subplot(grid[0, 0])
    _draw_starts(ax, area, starts, swarm_ids, regions, highlight=collisions > 0)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    ax.set_title(f"start positions of {len(rows)} repetitions", fontsize=10)

    ax = fig.add_subplot(grid[0, 1])
    bins = np.arange(collisions.max() + 2) - 0.5
    ax.hist(collisions, bins=bins, color="0.35", rwidth=0.85)
    ax.set_xlabel("collisions (contact onsets) in the episode")
    ax.set_ylabel("episodes")
    ax.set_title(f"collisions: {int(collisions.sum())} in {int((collisions > 0).sum())} of {len(rows)} episodes", fontsize=10)
    if collisions.max() < 15:
        ax.set_xticks(np.arange(collisions.max() + 1))
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))

    ax = fig.add_subplot(grid[1, 0])
    bins = np.histogram_bin_edges(costs, bins=min(25, max(5, len(rows) // 3)))
    ax.hist([costs[:, j] for j in range(costs.shape[1])], bins=bins,  # bars side by side, no blended colours
            color=[swarm_color(j) for j in range(costs.shape[1])],
            label=[f"{swarm_label(j)}: mean {costs[:, j].mean():.3f}" for j in range(costs.shape[1])])
    ax.set_xlabel("final coverage cost H_j (2.3)")
    ax.set_ylabel("episodes")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize=8)
    ax.set_title("final coverage cost per swarm", fontsize=10)

    ax = fig.add_subplot(grid[1, 1])
    settled = np.array([s for s in settle if s is not None], float)
    never = sum(s is None for s in settle)
    if len(settled):
        ax.hist(settled, bins=min(25, max(5, len(settled) // 3)), color="#2ca02c", alpha=0.8)
    ax.set_xlabel("steps to settle (every agent slower than 1e-2 from then on)")
    ax.set_ylabel("episodes")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    mean = f"mean {settled.mean():.0f} steps" + (f" = t {settled.mean() * dt:.2f}" if dt else "") if len(settled) else ""
    ax.set_title(f"settle time: {len(settled)} settled{' (' + mean + ')' if mean else ''}, {never} never", fontsize=10)
    if not len(settled):
        ax.text(0.5, 0.5, f"no episode settled ({never} never)", transform=ax.transAxes, ha="center", va="center")
    shielded = "shielded" if report.get("shielded") else "no shield"
    fig.suptitle(title or f"{report.get('scenario', '')} Monte Carlo, {shielded}: min clearance "
                          f"{report.get('min_separation', math.nan):.3e}")
    fig.tight_layout()
    fig.savefig(path)
    return Path(path)


def animation(result, path, *, frames: int = 60, fps: int = 15, wind=None, recording=None,
              ellipses: bool | None = None, title: str | None = None, dt: float | None = None,
              progress: bool = False):
    """A GIF of the episode (Pillow writer), ``frames`` evenly spaced steps.

    Each frame carries the title (default: scenario, shielded or not), its step and time and
    every swarm's coverage cost H_j at that step; ``recording`` and ``ellipses`` as in
    :func:`trajectory_panels`; ``dt`` (default: the recording's) gives the frames' times;
    ``progress`` shows a tqdm bar over the frames.
    """
    from PIL import Image

    series = recording.series() if recording is not None else None
    show_ellipses, scale = _ellipse_settings(recording, ellipses, result.radii)
    fig, (ax,), side = area_figure(result.area, panel_in=4.6, title_lines=0, suptitle=True, dpi=80)
    fig.suptitle(title or f"{result.scenario}, {'shielded' if result.shielded else 'no shield'}")
    last = len(result.trajectory) - 1
    picks = np.unique(np.linspace(0, last, min(frames, last + 1)).round().astype(int))
    names = _names(result.swarm_ids)
    dt = dt if dt is not None else (recording.dt if recording is not None else None)

    def draw(s):
        ax.clear()
        marks = draw_world(
            ax, result.area, result.trajectory[s], result.radii, result.swarm_ids,
            trails=result.trajectory[: s + 1], wind=wind, swarm_names=names,
            centroids=_recorded(recording, s, "centroids"),
            ellipses=_recorded(recording, s, "ellipses") if show_ellipses else None, ellipse_scale=scale,
            collisions=_collisions_until(series, s),
        )
        lines = [f"step {s}" + (f"  t = {s * dt:.2f}" if dt else ""), _costs_text(_costs_at(result, s), names, sep="\n")]
        if series is not None:
            lines.append(f"collisions {int(series.collision_onsets[: s + 1].sum())}")
        draw_side_panel(side, marks, "\n".join(lines))

    images = []
    if progress:
        from tqdm import tqdm

        picks = tqdm(picks, unit="frame", desc="animation")
    for s in picks:  # each frame drawn once (matplotlib's FuncAnimation draws it twice)
        draw(s)
        fig.canvas.draw()
        images.append(Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()))
    images[0].save(str(path), save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return Path(path)

