"""swarm-cov: argument errors, JSON fields, worker-count independence."""

import json
import subprocess
import sys

import pytest

from swarm_cov_env import cli, scenarios
from swarm_cov_env.experiments import monte_carlo, repetition_seeds


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0 and "swarm-cov" in capsys.readouterr().out
    assert cli.main([]) == 2


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "--scenario", "nope"], "unknown scenario 'nope'"),
        (["run", "--scenario", "thesis", "--steps", "0"], "positive integer"),
        (["run", "--scenario", "thesis", "--steps", "ten"], "positive integer"),
        (["montecarlo", "--scenario", "thesis_montecarlo", "--reps", "2"], "--json"),
        (["montecarlo", "--scenario", "thesis_montecarlo", "--reps", "-1", "--json", "x.json"], "positive integer"),
    ],
)
def test_argument_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_run_writes_metrics_and_figures(tmp_path):
    out = tmp_path / "run"
    assert cli.main(["run", "--scenario", "thesis", "--steps", "60", "--out", str(out), "--no-animation",
                     "--no-progress"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("steps", "collisions", "min_separation", "final_coverage_cost", "final_positions", "scenario"):
        assert key in metrics
    assert metrics["steps"] == 60 and metrics["scenario"] == "thesis"
    assert len(metrics["final_coverage_cost"]) == 2
    assert set(metrics["final_positions"]) == {f"swarm{j}_{i}" for j in range(2) for i in range(4)}
    assert (out / "trajectories.png").stat().st_size > 10_000
    assert (out / "speed.png").stat().st_size > 5_000
    assert (out / "timeseries.png").stat().st_size > 10_000
    assert not (out / "animation.gif").exists()


def test_run_writes_the_gif_and_a_progress_bar(tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "run"
    assert cli.main(["run", "--scenario", "thesis_wind", "--steps", "50", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "50/50" in err and "step" in err  # the tqdm bar, on stderr
    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames == 51
    with Image.open(out / "timeseries.png") as image:
        assert image.size == (935, 880)


@pytest.mark.parametrize("command", [["demo"], ["run", "--scenario", "thesis"]])
def test_progress_and_ellipse_flags_parse(command):
    parser = cli.build_parser()
    args = parser.parse_args(command + ["--no-progress", "--no-ellipses"])
    assert args.no_progress is True and args.ellipses is False
    args = parser.parse_args(command)
    assert args.no_progress is False and args.ellipses is None  # None: on in the wind
    assert parser.parse_args(command + ["--ellipses"]).ellipses is True


def test_no_progress_prints_no_bar(tmp_path, capsys):
    assert cli.main(["run", "--scenario", "thesis", "--steps", "5", "--no-animation", "--no-progress",
                     "--out", str(tmp_path)]) == 0
    assert "step/s" not in capsys.readouterr().err


def test_ellipses_in_calm_air_are_an_argument_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["run", "--scenario", "thesis", "--steps", "5", "--ellipses", "--out", str(tmp_path)])
    assert e.value.code == 2 and "has no wind" in capsys.readouterr().err


def test_montecarlo_json_fields(tmp_path):
    path = tmp_path / "mc.json"
    assert cli.main(["montecarlo", "--scenario", "thesis_montecarlo", "--reps", "2", "--steps", "40",
                     "--json", str(path), "--no-progress"]) == 0
    report = json.loads(path.read_text())
    for key in ("reps", "collisions", "collision_episodes", "fallback_steps", "min_separation",
                "mean_final_coverage_cost", "per_rep"):
        assert key in report
    assert report["reps"] == 2 and len(report["per_rep"]) == 2
    assert path.with_suffix(".png").exists()


def test_montecarlo_does_not_depend_on_worker_count():
    cfg = scenarios.get("thesis_montecarlo")
    one = monte_carlo(cfg, 3, steps=30, workers=1, root_seed=5)
    two = monte_carlo(cfg, 3, steps=30, workers=2, root_seed=5)
    assert one["per_rep"] == two["per_rep"]
    assert repetition_seeds(5, 3) == repetition_seeds(5, 3) != repetition_seeds(6, 3)


def test_console_script_entry_point():
    out = subprocess.run([sys.executable, "-m", "swarm_cov_env.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "montecarlo" in out.stdout


def test_run_with_safety_buffer_keeps_the_clearance(tmp_path):
    out = tmp_path / "buffered"
    assert cli.main(["run", "--scenario", "thesis", "--steps", "700", "--safety-buffer", "0.05",
                     "--out", str(out), "--no-animation"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["collisions"] == 0 and metrics["min_separation"] > 0.05


def test_negative_safety_buffer_is_an_argument_error(capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "--scenario", "thesis", "--safety-buffer", "-1"])
    assert "number >= 0" in capsys.readouterr().err


def test_shield_settings_with_no_shield_are_an_argument_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["run", "--scenario", "thesis", "--no-shield", "--safety-buffer", "0.1"])
    assert exit_info.value.code == 2
    assert "--safety-buffer" in capsys.readouterr().err


def test_thesis_shield_is_one_argument_away(tmp_path):
    assert cli.main(["run", "--scenario", "thesis", "--steps", "20", "--shield", "thesis", "--no-animation",
                     "--out", str(tmp_path)]) == 0


def test_montecarlo_reports_the_buffer_it_used():
    report = monte_carlo(scenarios.get("thesis_montecarlo"), 1, steps=5)
    assert report["safety_buffer"] == pytest.approx(0.02)  # the default: 2 v_max dt
    assert monte_carlo(scenarios.get("thesis_montecarlo"), 1, steps=5, shield=None)["safety_buffer"] is None


@pytest.mark.parametrize(
    "argv, message",
    [
        (["demo", "--seed", "-1"], "seed >= 0"),
        (["run", "--scenario", "thesis", "--steps", "2", "--no-animation", "--out", "/dev/null/x"], "cannot write"),
    ],
)
def test_bad_seed_and_unwritable_output_are_messages_not_tracebacks(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_summary_says_never_and_prints_small_clearances_in_scientific_notation(tmp_path, capsys):
    assert cli.main(["run", "--scenario", "thesis", "--steps", "30", "--shield", "thesis", "--no-animation",
                     "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "converge never" in out and "min separation " in out and "e-" in out.split("min separation ")[1][:12]


def test_montecarlo_on_a_fixed_start_calm_scenario_notes_identical_repetitions(tmp_path, capsys):
    assert cli.main(["montecarlo", "--scenario", "thesis", "--reps", "2", "--steps", "3", "--no-progress",
                     "--json", str(tmp_path / "mc.json")]) == 0
    assert "every repetition is the same episode" in capsys.readouterr().err


def test_scenario_help_lists_the_scenarios(capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    assert "thesis_montecarlo_wind" in capsys.readouterr().out
