"""Figures: the per-step series against a hand-run episode, the arrow mask, the layout (no text
over the area), figure sizes, ellipse magnification, and that closing the env frees its figure."""

import matplotlib.pyplot as plt
import numpy as np
import pytest
from PIL import Image

from swarm_cov_env import figures, render, scenarios
from swarm_cov_env.config import EnvConfig, ShieldConfig, SwarmConfig, WindConfig
from swarm_cov_env.experiments import run_episode
from swarm_cov_env.factory import make_env
from swarm_cov_env.policies import LloydPolicy

SQUARE = ((0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0))
WIDE_THIN = ((0.0, 0.0), (20.0, 0.0), (20.0, 2.0), (0.0, 2.0))


def _hand_run(scenario, shield, steps):
    """Step the env by hand; keep its infos and what the env itself says at every step."""
    env = make_env(scenario, shield)
    base = env.unwrapped
    policy = LloydPolicy(env)
    observations, infos = env.reset(seed=0)
    rows, costs, collisions, starts = [infos], [base.coverage_costs.copy()], [0], base.positions.copy()
    for _ in range(steps):
        observations, _, _, _, infos = env.step(policy(observations))
        rows.append(infos)
        costs.append(base.coverage_costs.copy())
        collisions.append(base.metrics["collisions"])
    return env, rows, np.array(costs), np.array(collisions), starts


def test_step_series_matches_a_hand_run_with_the_shield():
    env, rows, costs, _, starts = _hand_run("thesis_wind", ShieldConfig(), 40)
    base = env.unwrapped
    series = figures.step_series(rows, base.possible_agents, base.swarm_ids)
    assert series.shielded and series.coverage_cost.shape == (41, 2)
    np.testing.assert_array_equal(series.coverage_cost, costs)
    # Row 0: the starts' smallest pairwise clearance.
    gaps = np.linalg.norm(starts[:, None] - starts[None], axis=-1) - (base.radii[:, None] + base.radii[None])
    np.fill_diagonal(gaps, np.inf)
    assert series.min_clearance[0] == pytest.approx(gaps.min(), abs=1e-12)
    assert series.min_clearance.min() == base.metrics["min_separation"]
    m = env.shield_metrics
    assert series.intervened[0] == 0 and series.intervened.sum() == m["interventions"] > 0
    assert series.fallback.sum() == m["fallback_steps"] and series.repaired.sum() == m["repaired_steps"]
    assert series.intervened.max() <= base.n_agents


def test_step_series_counts_each_collision_onset_once_where_the_env_counted_it():
    env, rows, _, collisions, _ = _hand_run("thesis", None, 700)
    base = env.unwrapped
    series = figures.step_series(rows, base.possible_agents, base.swarm_ids)
    assert not series.shielded and not series.intervened.any()
    assert series.collision_onsets.sum() == base.metrics["collisions"] == 4
    np.testing.assert_array_equal(np.cumsum(series.collision_onsets), collisions)
    assert len(series.collision_points) == 2 * 4  # both agents of every pair
    assert (series.min_clearance[series.collision_onsets > 0] <= 0).all()


def test_step_series_on_hand_made_infos():
    def info(cost, clear, onsets=0, shield=None, position=(0.0, 0.0)):
        row = {"coverage_cost": cost, "min_separation": clear, "collision_onsets": onsets, "position": position}
        if shield is not None:
            row["shield"] = dict(intervened=shield[0], fallback=shield[1], repaired=shield[2], saturated=False)
        return row

    agents, ids = ["swarm0_0", "swarm1_0", "swarm1_1"], [0, 1, 1]
    rows = [
        {"swarm0_0": info(5.0, 0.3), "swarm1_0": info(7.0, 0.3), "swarm1_1": info(7.0, 0.5)},
        {"swarm0_0": info(4.0, 0.1, 0, (True, False, False)), "swarm1_0": info(6.0, 0.1, 0, (True, True, False)),
         "swarm1_1": info(6.0, 0.2, 0, (False, False, True))},
        {"swarm0_0": info(3.0, -0.1, 1, (False, False, False), (1.0, 2.0)),
         "swarm1_0": info(5.0, -0.1, 1, (True, False, False), (1.1, 2.0)),
         "swarm1_1": info(5.0, 0.4, 0, (False, False, False))},
    ]
    s = figures.step_series(rows, agents, ids)
    np.testing.assert_array_equal(s.coverage_cost, [[5, 7], [4, 6], [3, 5]])
    np.testing.assert_array_equal(s.min_clearance, [0.3, 0.1, -0.1])
    np.testing.assert_array_equal(s.collision_onsets, [0, 0, 1])
    np.testing.assert_array_equal(s.intervened, [0, 2, 1])
    np.testing.assert_array_equal(s.fallback, [0, 1, 0])
    np.testing.assert_array_equal(s.repaired, [0, 1, 0])
    np.testing.assert_array_equal(s.collision_points, [[1.0, 2.0], [1.1, 2.0]])
    np.testing.assert_array_equal(s.collision_steps, [2, 2])
    with pytest.raises(ValueError, match="lack agent"):
        figures.step_series([{"swarm0_0": rows[0]["swarm0_0"]}], agents, ids)
    with pytest.raises(ValueError, match="empty"):
        figures.step_series([], agents, ids)


def test_clearance_axis_is_linear_one_decade_below_the_smallest_positive_clearance():
    assert figures.clearance_linthresh([0.5, 4e-9, -0.4]) == pytest.approx(1e-10)
    assert figures.clearance_linthresh([0.1, 0.2]) == figures.LINTHRESH_RANGE[1]
    assert figures.clearance_linthresh([-0.4, 0.0, np.inf]) == figures.LINTHRESH_RANGE[1]
    assert figures.clearance_linthresh([1e-20]) == figures.LINTHRESH_RANGE[0]


def test_wind_arrow_mask_keeps_only_arrows_wholly_inside():
    triangle = ((0.0, 0.0), (4.0, 0.0), (0.0, 4.0))
    points = np.array([[1.0, 1.0], [1.0, 1.0], [3.5, 3.5], [1.8, 1.8]])
    vectors = np.array([[1.0, 0.0], [10.0, 0.0], [0.0, 0.0], [1.0, 1.0]])
    # length 1 per unit speed: (1,1)+-0.5 inside; the long arrow pokes out; (3.5,3.5) is outside;
    # (1.8,1.8)+-(0.5,0.5) ends at (2.3,2.3), beyond the hypotenuse x + y = 4.
    np.testing.assert_array_equal(render.wind_arrow_mask(points, vectors, triangle, 1.0), [True, False, False, False])
    with pytest.raises(ValueError, match="same shape"):
        render.wind_arrow_mask(points, vectors[:2], triangle, 1.0)


@pytest.mark.parametrize("area", [scenarios.THESIS_AREA, WIDE_THIN])
def test_wind_arrows_lie_inside_the_area(area):
    from swarm_cov_env.geometry import points_in_convex_polygon
    from swarm_cov_env.wind import thesis_wind

    points, vectors, length = render.wind_arrows(area, lambda p: thesis_wind(p, 0.0))
    assert len(points) >= 20
    half = 0.5 * length * vectors
    assert points_in_convex_polygon(points - half, np.asarray(area)).all()
    assert points_in_convex_polygon(points + half, np.asarray(area)).all()
    assert np.linalg.norm(vectors, axis=1).max() * length <= 2.0  # arrows no longer than a lattice cell


def _overlaps(a, b) -> bool:
    return a.x0 < b.x1 - 0.5 and b.x0 < a.x1 - 0.5 and a.y0 < b.y1 - 0.5 and b.y0 < a.y1 - 0.5


def _wide_config():
    return EnvConfig(area=WIDE_THIN, swarms=(SwarmConfig(5), SwarmConfig(4)),
                     wind=WindConfig(field="uniform", velocity=(0.3, 0.1)), max_cycles=50, name="wide")


@pytest.mark.parametrize("scenario", ["thesis_wind", "wide"])
def test_rgb_array_frame_puts_no_text_over_the_area(scenario):
    config = _wide_config() if scenario == "wide" else scenarios.get(scenario)
    env = make_env(config, ShieldConfig(), render_mode="rgb_array", render_ellipses=True)
    observations, _ = env.reset(seed=0)
    policy = LloydPolicy(env)
    for _ in range(3):
        observations, *_ = env.step(policy(observations))
    frame = env.render()
    renderer = env.unwrapped._renderer
    fig, ax = renderer.fig, renderer.ax
    r = fig.canvas.get_renderer()
    area_box = ax.get_window_extent(r)
    side_artists = [t for a in {id(x): x for x in renderer.side.values()}.values() for t in a.texts]
    side_artists += [a.get_legend() for a in renderer.side.values() if a.get_legend() is not None]
    side_artists += [k.text for k in ax.artists]  # the wind's quiver key (its label)
    assert len(side_artists) >= 3 and not ax.texts and ax.get_legend() is None
    for artist in side_artists:
        assert not _overlaps(artist.get_window_extent(r), area_box), artist
    height, width, _ = frame.shape
    assert (width, height) == fig.canvas.get_width_height()
    if scenario == "wide":
        assert width > height  # the side panel is below a wide area
    env.close()


@pytest.mark.parametrize("mode", ["rgb_array", "human"])
def test_close_frees_the_render_figure(mode):
    before = len(plt.get_fignums())
    interactive = plt.isinteractive()
    env = make_env("thesis", None, render_mode=mode)
    observations, _ = env.reset(seed=0)
    env.step(LloydPolicy(env)(observations))  # "human" renders every step
    frame = env.render()
    assert (frame is None) == (mode == "human")
    assert len(plt.get_fignums()) == before + (mode == "human")
    env.close()
    assert len(plt.get_fignums()) == before and env.unwrapped._renderer is None
    assert plt.isinteractive() == interactive


def test_legend_names_swarms_from_zero_and_says_the_ellipse_magnification():
    from matplotlib.figure import Figure

    S = np.array([[[1e-4, 0.0], [0.0, 4e-6]]] * 2)  # semi-axes 0.01 and 0.002
    k = render.nice_magnification(S, [0.2, 0.2])
    assert k == 20.0  # 1.2 x 0.2 / 0.01 = 24, rounded down to the 1-2-5 number 20
    assert render.nice_magnification(np.zeros((2, 2, 2)), [0.2, 0.2]) == 1.0
    ax = Figure().add_subplot()
    marks = render.draw_world(ax, SQUARE, [[1.0, 1.0], [3.0, 3.0]], [0.2, 0.2], [0, 1], ellipses=S,
                              centroids=[[1.5, 1.5], [2.5, 2.5]], collisions=np.zeros((0, 2)),
                              trails=np.array([[[0.5, 0.5], [3.5, 3.5]], [[1.0, 1.0], [3.0, 3.0]]]))
    labels = [h.get_label() for h in marks.handles]
    assert labels[:2] == ["swarm 0: agent, safety disc", "swarm 1: agent, safety disc"]
    for needed in ("start", "trajectory", "cell centroid", "Voronoi cells (own swarm's)",
                   "wind-error ellipse, magnified x20", "agent at a collision onset"):
        assert needed in labels
    assert render.swarm_label(0) == "swarm 0" and render.swarm_label(1, "scouts") == "swarm 1 (scouts)"


def _size(path):
    with Image.open(path) as image:
        image.verify()
    with Image.open(path) as image:
        return image.size, getattr(image, "n_frames", 1)


def test_figures_of_a_recorded_wind_episode_have_their_sizes(tmp_path):
    from swarm_cov_env.wind import thesis_wind

    recorder = figures.EpisodeRecorder()
    result = run_episode(scenarios.get("thesis_wind"), shield=ShieldConfig(), seed=0, steps=20, observer=recorder)
    assert recorder.centroids.shape == (21, 8, 2) and recorder.ellipses.shape == (21, 8, 2, 2)
    wind = lambda p: thesis_wind(p, 0.0)  # noqa: E731
    panels = figures.trajectory_panels(result, tmp_path / "p.png", wind=wind, recording=recorder, title="t")
    fig, _, _ = render.area_figure(result.area, rows=2, cols=2, panel_in=4.6, title_lines=2, suptitle=True, dpi=110)
    assert _size(panels) == (fig.canvas.get_width_height(), 1)
    series = figures.timeseries_plot(recorder.series(), tmp_path / "ts.png", dt=0.01)
    assert _size(series) == ((935, 880), 1)
    gif = figures.animation(result, tmp_path / "a.gif", wind=wind, recording=recorder, frames=5)
    fig, _, _ = render.area_figure(result.area, panel_in=4.6, title_lines=0, suptitle=True, dpi=80)
    assert _size(gif) == (fig.canvas.get_width_height(), 5)
    with pytest.raises(ValueError, match="in the wind"):
        calm = figures.EpisodeRecorder()
        calm_result = run_episode(scenarios.get("thesis"), seed=0, steps=2, observer=calm)
        figures.trajectory_panels(calm_result, tmp_path / "c.png", recording=calm, ellipses=True)


def test_montecarlo_plot_shows_outcomes(tmp_path):
    from swarm_cov_env.experiments import monte_carlo

    config = scenarios.get("thesis_montecarlo")
    report = monte_carlo(config, 2, steps=30, shield=None)
    ids = np.repeat(np.arange(config.n_swarms), [s.n_agents for s in config.swarms])
    path = figures.montecarlo_plot(report, config.area, ids, tmp_path / "mc.png", dt=config.dt)
    assert _size(path) == ((1200, 950), 1)
    with pytest.raises(ValueError, match="per_rep"):
        figures.montecarlo_plot({"per_rep": []}, config.area, ids, tmp_path / "x.png")
