"""Monte Carlo on batched worlds: the same per-repetition rows as one episode at a time."""

import dataclasses

import numpy as np
import pytest

from swarm_cov_env import experiments as ex
from swarm_cov_env import scenarios
from swarm_cov_env.config import ShieldConfig, WindConfig


@pytest.mark.parametrize(
    "name, shield",
    [
        ("thesis_montecarlo", ShieldConfig()),
        ("thesis_montecarlo", None),
        ("thesis_montecarlo", ShieldConfig.thesis()),
        ("thesis_montecarlo_wind", ShieldConfig()),
        ("thesis_wind_gnss", ShieldConfig()),
    ],
)
def test_batched_repetitions_give_the_rows_of_single_episodes(name, shield):
    config = scenarios.get(name)
    seeds = ex.repetition_seeds(3, 5)
    batched = ex.batched_repetitions(config, shield, seeds, 120)
    single = [ex._one_repetition((config, shield, s, 120)) for s in seeds]
    assert batched == single
    if name.startswith("thesis_montecarlo"):  # random starts: five different episodes
        assert len({tuple(map(tuple, r["start_positions"])) for r in batched}) == 5
    else:  # fixed starts; the seeds draw the position errors and the wind's
        assert len({tuple(r["final_coverage_cost"]) for r in batched}) == 5


def test_batches_split_and_converge_like_run_episode(monkeypatch):
    """More seeds than one batch holds, and episodes long enough to converge and settle."""
    monkeypatch.setattr(ex, "BATCH_WORLDS", 2)
    config = scenarios.get("thesis_montecarlo")
    seeds = ex.repetition_seeds(0, 3)
    batched = ex.batched_repetitions(config, None, seeds, 900)
    assert batched == [ex._one_repetition((config, None, s, 900)) for s in seeds]
    assert any(r["steps_to_converge"] is not None for r in batched)
    assert any(r["steps_to_settle"] is not None for r in batched)


def test_monte_carlo_uses_the_batch_where_it_models_the_world(monkeypatch):
    config = scenarios.get("thesis_montecarlo")
    calls = []
    original = ex.batched_repetitions
    monkeypatch.setattr(ex, "batched_repetitions", lambda *a: calls.append(a) or original(*a))
    report = ex.monte_carlo(config, 4, steps=60)
    assert calls and report["reps"] == 4 and [r["rep"] for r in report["per_rep"]] == [0, 1, 2, 3]
    # others="model" and a wind callable run episode by episode
    assert not ex.batch_supported(config, ShieldConfig(others="model"))
    calls.clear()
    model = ex.monte_carlo(config, 2, steps=30, shield=ShieldConfig(others="model"))
    assert not calls and model["reps"] == 2
    gust = dataclasses.replace(config, wind=WindConfig(field=lambda x, t: np.zeros_like(x), max_speed=1.0))
    assert not ex.batch_supported(gust, ShieldConfig())
