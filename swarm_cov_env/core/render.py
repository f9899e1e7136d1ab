"""Matplotlib drawing of a multi-swarm coverage world (imported only when rendering or plotting).

:func:`draw_world` draws one frame onto any matplotlib ``Axes`` from plain arrays and returns
its legend entries, so the env's ``render()``, the thesis figures and user scripts all share it.
:func:`area_figure` lays out a figure whose area axes have the area's aspect ratio, with a side
panel beside them (or below them, for a wide area) that :func:`draw_side_panel` fills with the
text, the legend and the wind's scale arrow: nothing is written over the area. :class:`Renderer`
is the env's ``render()`` backend for ``"rgb_array"`` and ``"human"``.

Swarms are numbered from 0, as the agent names are (``swarm0_1`` is agent 1 of swarm 0): the
legends say "swarm 0", "swarm 1". The thesis calls them S1, S2.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

try:
    import matplotlib  # noqa: F401
except ImportError as exc:  # pragma: no cover - matplotlib is a core dependency
    raise ImportError("rendering needs matplotlib: pip install matplotlib") from exc

from swarm_cov_env.geometry import points_in_convex_polygon, voronoi_cells

__all__ = [
    "SWARM_COLORS",
    "swarm_color",
    "swarm_label",
    "nice_magnification",
    "wind_arrow_mask",
    "wind_arrows",
    "WorldMarks",
    "draw_world",
    "area_figure",
    "draw_side_panel",
    "Renderer",
]

# Swarm colours: swarm 0 red and swarm 1 blue, as in the thesis figures; then tab10.
SWARM_COLORS = ("#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf")
MARK_COLOR = "0.15"  # marks that mean the same for every swarm (starts, centroids, ellipses) in the legend
TRAIL_WIDTH = 1.0
WIND_GRID = 9  # wind arrows on a lattice of about WIND_GRID x WIND_GRID square cells over the bounding box, kept inside the area
WIND_ARROW_FILL = 0.8  # the fastest arrow is this fraction of the lattice spacing long
# Uncertainty ellipses live in velocity space (semi-axes ~0.01 in the thesis wind); they are
# drawn centred on their agent, magnified so the largest is about this fraction of the mean
# agent radius, by a 1-2-5 factor named in the legend.
ELLIPSE_TARGET = 1.2
PAD_FRACTION = 0.05  # axes limits: the area's bounding box plus this fraction of its longer side
WIDE = 1.6  # areas wider than this (width / height, with the pad) get their side panel below


def swarm_color(j: int) -> str:
    return SWARM_COLORS[j % len(SWARM_COLORS)]


def swarm_label(j: int, name: str | None = None) -> str:
    """``"swarm j"`` (0-based, as in the agent names); a custom display name is added in brackets."""
    label = f"swarm {j}"
    return label if not name or name in (f"swarm{j}", label) else f"{label} ({name})"


def _one_two_five(x: float, *, up: bool) -> float:
    """The 1-2-5 number next to ``x > 0`` (above it if ``up``, else below or equal)."""
    exponent = math.floor(math.log10(x))
    steps = [m * 10.0**e for e in (exponent - 1, exponent, exponent + 1) for m in (1, 2, 5)]
    return min(s for s in steps if s >= x) if up else max(s for s in steps if s <= x * (1 + 1e-12))


def nice_magnification(ellipses, radii, target: float = ELLIPSE_TARGET) -> float:
    """A 1-2-5 factor k that makes the largest semi-axis of ``ellipses`` about ``target``
    times the mean radius when drawn k times larger; 1 when every ellipse is a point.

    Args:
        ellipses: (..., 2, 2) shape matrices S (semi-axes are the square roots of the
            eigenvalues).
        radii: the agents' radii.
    """
    S = np.asarray(ellipses, float).reshape(-1, 2, 2)
    if not len(S):
        return 1.0
    largest = float(np.sqrt(np.clip(np.linalg.eigvalsh(S), 0.0, None)).max())
    if not largest > 0.0:
        return 1.0
    return _one_two_five(target * float(np.mean(radii)) / largest, up=False)


def wind_arrow_mask(points, vectors, area, length_per_speed: float) -> np.ndarray:
    """Which arrows lie wholly inside the area: (m,) bool.

    An arrow is drawn centred on its point (``pivot="middle"``), from
    ``p - length_per_speed v / 2`` to ``p + length_per_speed v / 2``; it is kept when both ends
    are inside the convex ``area`` (boundary included).

    Args:
        points: (m, 2) arrow centres; vectors: (m, 2) wind velocities there.
        area: (k, 2) convex polygon.
        length_per_speed: drawn length per unit of wind speed (area units).
    """
    points = np.asarray(points, float).reshape(-1, 2)
    vectors = np.asarray(vectors, float).reshape(-1, 2)
    if points.shape != vectors.shape:
        raise ValueError(f"points and vectors must have the same shape (m, 2), got {points.shape} and {vectors.shape}")
    half = 0.5 * float(length_per_speed) * vectors
    area = np.asarray(area, float)
    return points_in_convex_polygon(points - half, area) & points_in_convex_polygon(points + half, area)


def wind_arrows(area, wind, n: int = WIND_GRID):
    """The wind's arrow field over the area: lattice points whose arrow lies inside it.

    Args:
        area: (k, 2) convex polygon; wind: callable ``f(points (m, 2)) -> (m, 2)``.
        n: about n x n lattice points over the bounding box (square cells).
    Returns:
        (points (m, 2), vectors (m, 2), length_per_speed): the fastest arrow is
        WIND_ARROW_FILL of the lattice spacing long; no arrows when the wind is zero.
    """
    area = np.asarray(area, float)
    lo, hi = area.min(axis=0), area.max(axis=0)
    extent = hi - lo
    # A square lattice of about n x n points over the bounding box's area (fewer along a short
    # side), at the centres of its cells, so no point sits on an axis-aligned edge.
    spacing = math.sqrt(float(extent[0] * extent[1])) / n
    counts = np.maximum(1, np.round(extent / spacing)).astype(int)
    step = extent / counts
    gx, gy = np.meshgrid(lo[0] + step[0] * (np.arange(counts[0]) + 0.5), lo[1] + step[1] * (np.arange(counts[1]) + 0.5))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    grid = grid[points_in_convex_polygon(grid, area)]
    vectors = np.asarray(wind(grid), float).reshape(-1, 2) if len(grid) else np.zeros((0, 2))
    speed = float(np.linalg.norm(vectors, axis=1).max()) if len(vectors) else 0.0
    if not speed > 0.0:
        return np.zeros((0, 2)), np.zeros((0, 2)), 1.0
    length_per_speed = WIND_ARROW_FILL * float(step.min()) / speed
    keep = wind_arrow_mask(grid, vectors, area, length_per_speed)
    return grid[keep], vectors[keep], length_per_speed


class WorldMarks(NamedTuple):
    """What :func:`draw_world` drew: legend entries, and the wind arrows for a scale key."""

    handles: list
    quiver: object = None  # the matplotlib Quiver, or None without wind arrows
    wind_reference: float | None = None  # a 1-2-5 speed for the scale arrow


def _limits(area) -> tuple[tuple[float, float], tuple[float, float]]:
    area = np.asarray(area, float)
    pad = PAD_FRACTION * float(np.ptp(area, axis=0).max())
    lo, hi = area.min(axis=0) - pad, area.max(axis=0) + pad
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def draw_world(
    ax,
    area,
    positions,
    radii,
    swarm_ids,
    *,
    cells: bool = True,
    trails=None,
    wind=None,
    ellipses=None,
    ellipse_scale: float | None = None,
    centroids=None,
    collisions=None,
    title: str | None = None,
    text: str | None = None,
    swarm_names=None,
    legend: bool = False,
    density=None,
    frame=None,
) -> WorldMarks:
    """Draw area, per-swarm Voronoi cells, agents with safety discs, starts, trails, centroids,
    wind, uncertainty ellipses and collisions; return the legend entries of what was drawn.

    Args:
        ax: a matplotlib Axes.
        area: (k, 2) vertices of Q.
        positions: (n, 2); radii: (n,); swarm_ids: (n,) int.
        cells: draw each swarm's Voronoi partition (2.1) in its colour (edges only).
        trails: None or (T, n, 2) positions over time; their first row is drawn as the starts.
        wind: None or a callable ``f(points (m, 2)) -> (m, 2)`` for the arrow field (arrows
            only inside the area, :func:`wind_arrows`).
        ellipses: None or (n, 2, 2) uncertainty shape matrices S (velocity units), drawn
            around each agent magnified by ``ellipse_scale`` (default: :func:`nice_magnification`).
        centroids: None or (n, 2) cell centroids CM_V (2.6), drawn as ``+`` in the swarm's colour.
        collisions: None or (m, 2) positions of the agents at their contact onsets (both agents
            of a pair), drawn as black stars.
        title: axes title; ``text`` is added to it as further lines (above the area, never on it).
        swarm_names: legend labels per swarm (default ``"swarm j"``).
        legend: also draw the legend outside the axes, to their right (figures made with
            :func:`area_figure` put it in the side panel instead, :func:`draw_side_panel`).
        density: None, or a density phi (``evaluate(points)``) drawn as grey shading inside
            the area (darker: denser), a Gaussian mixture's means as grey diamonds; a uniform
            density is not drawn.
        frame: None, or (m, 2) points whose bounding box sets the axes' limits instead of the
            area's (a scenario family's box, so every world's frame is the same).
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Ellipse, Polygon

    area = np.asarray(area, float)
    positions = np.asarray(positions, float)
    radii = np.asarray(radii, float)
    swarm_ids = np.asarray(swarm_ids, int)
    n_swarms = int(swarm_ids.max()) + 1 if len(swarm_ids) else 0
    names = list(swarm_names) if swarm_names is not None else [swarm_label(j) for j in range(n_swarms)]
    handles = [
        Line2D([], [], marker="o", linestyle="", markersize=8, markerfacecolor=swarm_color(j), markeredgecolor=swarm_color(j),
               alpha=0.6, label=f"{names[j]}: agent, safety disc")
        for j in range(n_swarms)
    ]
    ax.add_patch(Polygon(area, closed=True, fill=False, edgecolor="black", linewidth=1.5, zorder=1))
    if density is not None and hasattr(density, "means"):
        handles.append(_draw_density(ax, area, density))
    if cells:
        for j in range(n_swarms):
            members = np.flatnonzero(swarm_ids == j)
            for cell in voronoi_cells(positions[members], area):
                if len(cell) >= 3:  # edges only: every swarm's cells cover all of Q, so fills would blend
                    ax.add_patch(Polygon(cell, closed=True, fill=False, edgecolor=swarm_color(j), linewidth=0.6,
                                         linestyle="--", alpha=0.6, zorder=2))
        handles.append(Line2D([], [], color=MARK_COLOR, linewidth=0.8, linestyle="--", label="Voronoi cells (own swarm's)"))
    quiver, reference = None, None
    if wind is not None:
        points, vectors, length_per_speed = wind_arrows(area, wind)
        if len(points):
            quiver = ax.quiver(points[:, 0], points[:, 1], vectors[:, 0], vectors[:, 1], color="0.6", angles="xy",
                               scale_units="xy", scale=1.0 / length_per_speed, pivot="middle", width=0.003, zorder=1)
            reference = _one_two_five(float(np.linalg.norm(vectors, axis=1).max()), up=False)
    if trails is not None:
        trails = np.asarray(trails, float)
        for i in range(len(positions)):
            color = swarm_color(swarm_ids[i])
            ax.plot(trails[:, i, 0], trails[:, i, 1], color=color, linewidth=TRAIL_WIDTH, alpha=0.8, zorder=3)
            ax.plot(*trails[0, i], marker="x", color=color, markersize=5, alpha=0.9, zorder=3)
        handles.append(Line2D([], [], marker="x", linestyle="", color=MARK_COLOR, markersize=6, label="start"))
        handles.append(Line2D([], [], color=MARK_COLOR, linewidth=TRAIL_WIDTH, label="trajectory"))
    for i, (p, r) in enumerate(zip(positions, radii)):
        color = swarm_color(swarm_ids[i])
        ax.add_patch(Circle(p, r, facecolor=color, alpha=0.25, edgecolor=color, linewidth=1.0, zorder=4))
        ax.plot(*p, "o", color=color, markersize=3, zorder=5)
    if centroids is not None:
        centroids = np.asarray(centroids, float)
        for j in range(n_swarms):
            c = centroids[swarm_ids == j]
            ax.plot(c[:, 0], c[:, 1], "+", color=swarm_color(j), markersize=9, markeredgewidth=1.6, zorder=6)
        handles.append(Line2D([], [], marker="+", linestyle="", color=MARK_COLOR, markersize=9, markeredgewidth=1.6,
                              label="cell centroid"))
    if ellipses is not None:
        ellipses = np.asarray(ellipses, float)
        scale = nice_magnification(ellipses, radii) if ellipse_scale is None else float(ellipse_scale)
        for p, S in zip(positions, ellipses):
            w, vecs = np.linalg.eigh(S)
            w = np.sqrt(np.clip(w, 0, None)) * scale
            angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
            ax.add_patch(Ellipse(p, 2 * w[1], 2 * w[0], angle=angle, fill=False, edgecolor="black", linewidth=0.9, zorder=7))
        handles.append(Line2D([], [], marker="o", linestyle="", markerfacecolor="none", markeredgecolor="black",
                              markersize=7, label=f"wind-error ellipse, magnified x{scale:g}"))
    if collisions is not None and len(collisions):
        c = np.asarray(collisions, float).reshape(-1, 2)
        ax.plot(c[:, 0], c[:, 1], "*", color="black", markersize=11, markeredgecolor="yellow", markeredgewidth=0.6, zorder=8)
    if collisions is not None:
        handles.append(Line2D([], [], marker="*", linestyle="", color="black", markeredgecolor="yellow", markersize=11,
                              label="agent at a collision onset"))
    full_title = "\n".join(t for t in (title, text) if t)
    if full_title:
        ax.set_title(full_title, fontsize=9)
    xlim, ylim = _limits(area if frame is None else frame)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    marks = WorldMarks(handles, quiver, reference)
    if legend:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, frameon=False)
        if quiver is not None:
            ax.quiverkey(quiver, 1.06, 0.02, reference, f"wind speed {reference:g}", labelpos="E", coordinates="axes",
                         fontproperties={"size": 7})
    return marks


def _draw_density(ax, area, density, resolution: int = 160):
    """Grey shading of phi over the area (masked outside it) and the mixture's means; returns
    the legend entry."""
    from matplotlib.lines import Line2D

    lo, hi = area.min(axis=0), area.max(axis=0)
    xs, ys = np.linspace(lo[0], hi[0], resolution), np.linspace(lo[1], hi[1], resolution)
    points = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    values = density.evaluate(points).reshape(resolution, resolution)
    inside = points_in_convex_polygon(points, area).reshape(resolution, resolution)
    ax.imshow(np.ma.masked_where(~inside, values), extent=(lo[0], hi[0], lo[1], hi[1]), origin="lower",
              cmap="Greys", alpha=0.45, vmin=0.0, interpolation="bilinear", zorder=0)
    means = np.asarray(density.means, float)
    ax.plot(means[:, 0], means[:, 1], "D", color="0.35", markersize=5, zorder=1)
    return Line2D([], [], marker="D", linestyle="", color="0.35", markersize=5,
                  label="density (grey) and its means")


# Figure layout, in inches.
_MARGIN_LEFT, _MARGIN_RIGHT, _MARGIN_BOTTOM = 0.6, 0.2, 0.5
_SIDE_WIDTH, _SIDE_HEIGHT = 2.7, 1.9


def area_figure(area, *, rows: int = 1, cols: int = 1, panel_in: float = 5.0, title_lines: int = 1,
                suptitle: bool = False, dpi: float = 100, layout: str = "auto", pyplot: bool = False):
    """A figure of ``rows x cols`` area axes shaped like the area, and a side panel.

    The side panel is to the right of the axes, or below them for an area wider than
    ``WIDE`` (``layout="auto"``; or ``"right"``, ``"below"``); :func:`draw_side_panel` fills it.

    Args:
        panel_in: the longer side of one area box, inches (a wide area's box is 1.5 x longer).
        title_lines: lines of each axes title (room is left above every axes).
        suptitle: leave room for a figure title.
        pyplot: make the figure with ``pyplot.figure`` (for ``"human"`` rendering, which
            ``pyplot.close`` must then free) instead of a bare Agg ``Figure``.
    Returns:
        (fig, axes: list of rows * cols Axes, side: dict with ``"text"`` and ``"legend"`` Axes
        (one Axes for both to the right of the figure; two side by side below it)).
    """
    if layout not in ("auto", "right", "below"):
        raise ValueError(f"layout must be 'auto', 'right' or 'below', got {layout!r}")
    xlim, ylim = _limits(area)
    width, height = xlim[1] - xlim[0], ylim[1] - ylim[0]
    if layout == "auto":
        layout = "below" if width / height > WIDE else "right"
    longest = panel_in * (1.5 if layout == "below" else 1.0)
    if width >= height:
        pw, ph = longest, longest * height / width
    else:
        pw, ph = longest * width / height, longest
    top = 0.25 + 0.17 * title_lines
    cell_w, cell_h = _MARGIN_LEFT + pw + _MARGIN_RIGHT, _MARGIN_BOTTOM + ph + top
    head = 0.45 if suptitle else 0.0
    fig_w = cols * cell_w + (_SIDE_WIDTH if layout == "right" else 0.0)
    fig_h = head + rows * cell_h + (_SIDE_HEIGHT if layout == "below" else 0.0)
    if layout == "below":
        fig_w = max(fig_w, 7.5)
    if pyplot:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(fig_w, fig_h), dpi=dpi)
    else:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(fig_w, fig_h), dpi=dpi)
        FigureCanvasAgg(fig)
    base = _SIDE_HEIGHT if layout == "below" else 0.0
    axes = []
    for r in range(rows):
        for c in range(cols):
            x0 = c * cell_w + _MARGIN_LEFT
            y0 = base + (rows - 1 - r) * cell_h + _MARGIN_BOTTOM
            axes.append(fig.add_axes((x0 / fig_w, y0 / fig_h, pw / fig_w, ph / fig_h)))
    if layout == "right":
        x0 = cols * cell_w + 0.1
        side = fig.add_axes((x0 / fig_w, 0.3 / fig_h, (_SIDE_WIDTH - 0.2) / fig_w, (fig_h - head - 0.6) / fig_h))
        panels = {"text": side, "legend": side}
    else:
        h = (_SIDE_HEIGHT - 0.25) / fig_h
        panels = {
            "text": fig.add_axes((0.1 / fig_w, 0.1 / fig_h, 0.36, h)),
            "legend": fig.add_axes((0.4, 0.1 / fig_h, 0.58, h)),
        }
    for a in set(panels.values()):
        a.set_axis_off()
    return fig, axes, panels


def draw_side_panel(side: dict, marks: WorldMarks, text: str | None = None) -> None:
    """Fill the side panel of :func:`area_figure`: the text, then the legend, then the wind's
    scale arrow (a quiver key of ``marks.wind_reference``, drawn at the arrows' scale)."""
    text_ax, legend_ax = side["text"], side["legend"]
    for a in {id(text_ax): text_ax, id(legend_ax): legend_ax}.values():
        a.clear()
        a.set_axis_off()
    fig = text_ax.figure
    renderer = fig.canvas.get_renderer()
    y = 1.0
    if text:
        t = text_ax.text(0.0, 1.0, text, va="top", ha="left", fontsize=8, family="monospace", transform=text_ax.transAxes)
        if text_ax is legend_ax:
            y = t.get_window_extent(renderer).transformed(text_ax.transAxes.inverted()).y0 - 0.04
    two_columns = text_ax is not legend_ax and len(marks.handles) > 4
    if marks.handles:
        leg = legend_ax.legend(handles=marks.handles, loc="upper left", bbox_to_anchor=(0.0, y), fontsize=8,
                               frameon=False, borderaxespad=0.0, ncol=2 if two_columns else 1, handletextpad=0.4)
        y = leg.get_window_extent(renderer).transformed(legend_ax.transAxes.inverted()).y0 - 0.06
    if marks.quiver is not None:
        x_fig, y_fig = fig.transFigure.inverted().transform(legend_ax.transAxes.transform((0.12, max(y, 0.02))))
        key = marks.quiver.axes.quiverkey(marks.quiver, x_fig, y_fig, marks.wind_reference,
                                          f"wind, arrow for speed {marks.wind_reference:g}", labelpos="E",
                                          coordinates="figure", fontproperties={"size": 8})
        key.set_clip_on(False)


class Renderer:
    """The env's ``render()`` backend: one figure (area axes and a side panel), redrawn per call.

    The frame's size follows the area's shape (the side panel goes below a wide area); it is
    the same for every frame of an env. :meth:`close` frees the figure.
    """

    PANEL_IN = 5.0
    DPI = 100

    def __init__(self, env):
        self.env = env
        self._ellipse_scale = None  # fixed at the first frame, so the legend's factor stays put
        # A family's worlds differ: the frame is the family's box, the same for every world.
        family = getattr(env, "family", None)
        box = None if family is None else family.observation_scale()
        self.frame = None if box is None else np.array([box.area_low, box.area_high])
        self.fig, (self.ax,), self.side = area_figure(env.area if self.frame is None else self.frame,
                                                      panel_in=self.PANEL_IN, dpi=self.DPI,
                                                      pyplot=env.render_mode == "human")
        self._was_interactive = None
        if env.render_mode == "human":
            import matplotlib.pyplot as plt

            self._was_interactive = plt.isinteractive()
            plt.ion()

    def _draw(self) -> None:
        env = self.env
        self.ax.clear()
        names = [swarm_label(j, s.name) for j, s in enumerate(env.config.swarms)]
        costs = "\n".join(f"H {name} = {c:.3f}" for name, c in zip(names, env.coverage_costs))
        text = f"step {env.num_steps}  t = {env.time:.2f}\n{costs}\ncollisions {env.metrics['collisions']}"
        world = env.world
        calm = world.is_calm
        trajectory = np.asarray(env.trajectory) if len(env.trajectory) > 1 else None
        ellipses = None if calm or not getattr(env, "render_ellipses", False) else env.uncertainty
        if ellipses is not None and self._ellipse_scale is None:
            self._ellipse_scale = nice_magnification(ellipses, env.radii)
        marks = draw_world(
            self.ax,
            env.area,
            env.positions,
            env.radii,
            env.swarm_ids,
            trails=trajectory,
            wind=None if calm else (lambda p: world.wind_at(p, world.time)),
            ellipses=ellipses,
            ellipse_scale=self._ellipse_scale,
            centroids=env.cell_centroids,
            swarm_names=names,
            density=world.density_now,
            frame=self.frame,
        )
        draw_side_panel(self.side, marks, text)

    def render(self, mode: str):
        self._draw()
        if mode == "rgb_array":
            self.fig.canvas.draw()
            return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()
        import matplotlib.pyplot as plt

        self.fig.canvas.draw_idle()
        plt.pause(1e-3)
        return None

    def close(self) -> None:
        """Free the figure (``pyplot.close`` in ``"human"`` mode, which also restores pyplot's
        interactive setting)."""
        if self.fig is not None and self.env.render_mode == "human":
            import matplotlib.pyplot as plt

            plt.close(self.fig)
            if not self._was_interactive:
                plt.ioff()
        self.fig = self.ax = self.side = None
