"""``swarm-cov``: run the thesis's simulations from the command line.

    swarm-cov demo [--out DIR] [--no-ellipses] [--no-progress]
    swarm-cov run --scenario NAME [--no-shield] [--steps N] [--seed S] [--out DIR] [--ellipses]
    swarm-cov montecarlo --scenario NAME --reps R [--workers W] [--no-shield] --json FILE
                         [--backend local|ray [--address auto|HOST:PORT]]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from swarm_cov_env import __version__

__all__ = ["main", "build_parser"]


def _integer_at_least(minimum: int, what: str):
    """An argparse type: an integer >= ``minimum``, or an error that says ``what`` is expected."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
        return value

    return parse


_positive_int = _integer_at_least(1, "a positive integer")
_seed = _integer_at_least(0, "an integer seed >= 0")


def _non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not value >= 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text}")
    return value


def _scenario_help(what: str) -> str:
    from swarm_cov_env import scenarios

    return f"{what}: one of {', '.join(scenarios.names())}"


def _scenario(text: str) -> str:
    from swarm_cov_env import scenarios

    if text not in scenarios.names():
        raise argparse.ArgumentTypeError(f"unknown scenario {text!r}; choose from {', '.join(scenarios.names())}")
    return text


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm-cov",
        description="Multi-swarm coverage control with an ORCA safety shield (thesis simulations).",
    )
    parser.add_argument("--version", action="version", version=f"swarm-cov {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    demo = sub.add_parser("demo", help="the shielded Example 4.1 (thesis_wind) with LloydPolicy")
    demo.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    demo.add_argument("--seed", type=_seed, default=0, help="reset seed (default 0)")
    _add_figure_arguments(demo)

    run = sub.add_parser("run", help="one episode of LloydPolicy on a scenario")
    run.add_argument("--scenario", type=_scenario, required=True, help=_scenario_help("scenario name"))
    run.add_argument("--no-shield", action="store_true", help="run without OrcaShield")
    run.add_argument("--steps", type=_positive_int, default=None, help="episode length (default: the scenario's max_cycles)")
    run.add_argument("--seed", type=_seed, default=0, help="reset seed (default 0)")
    run.add_argument("--out", type=Path, default=Path("out/run"), help="output folder (default out/run)")
    _add_shield_arguments(run)
    run.add_argument("--others", choices=("proposed", "model"), default=None,
                     help="shield mode for the others' preferred velocities (default: the shield's, proposed)")
    run.add_argument("--no-animation", action="store_true", help="skip the GIF")
    _add_figure_arguments(run)

    mc = sub.add_parser("montecarlo", help="repeated episodes with random starts")
    mc.add_argument("--scenario", type=_scenario, required=True,
                    help=_scenario_help("scenario name (random starts: thesis_montecarlo, thesis_montecarlo_wind)"))
    mc.add_argument("--reps", type=_positive_int, required=True, help="number of repetitions")
    mc.add_argument("--workers", type=_positive_int, default=1, help="worker processes (results do not depend on it)")
    mc.add_argument("--no-shield", action="store_true", help="run without OrcaShield")
    mc.add_argument("--steps", type=_positive_int, default=None, help="episode length (default: the scenario's max_cycles)")
    mc.add_argument("--seed", type=_seed, default=0, help="root seed; repetition seeds are derived from it (default 0)")
    mc.add_argument("--json", type=Path, required=True, help="output JSON file")
    mc.add_argument("--figure", type=Path, default=None,
                    help="figure of the starts and outcomes (collisions, final cost, settle time; default: beside the JSON)")
    mc.add_argument("--no-progress", action="store_true", help="no progress bar")
    mc.add_argument("--backend", choices=("local", "ray"), default="local",
                    help="local: this process or a pool of --workers processes; ray: Ray tasks over a cluster "
                         "(results do not depend on it)")
    mc.add_argument("--address", default=None,
                    help="ray: the cluster to join, 'auto' or HOST:PORT (default: $RAY_ADDRESS if set, "
                         "else a local Ray with --workers CPUs)")
    mc.add_argument("--batch-size", type=_positive_int, default=None,
                    help="ray: repetitions per task (default: about reps / (4 x the cluster's CPUs))")
    mc.add_argument("--ray-working-dir", type=Path, default=None,
                    help="ray: upload this folder to the cluster's workers (runtime_env working_dir; "
                         ".venv, out, .git, build left out)")
    _add_shield_arguments(mc)
    return parser


def _add_figure_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ellipses", action=argparse.BooleanOptionalAction, default=None,
                        help="draw the wind-error ellipses, magnified (default: on in the wind)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars (over the steps and the GIF frames)")


def _add_shield_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--shield", choices=("default", "thesis"), default="default",
                        help="shield settings: 'default' (ShieldConfig()) or 'thesis' (ShieldConfig.thesis(), "
                             "the thesis's Algorithms 1-2 exactly)")
    parser.add_argument("--safety-buffer", type=_non_negative, default=None,
                        help="OrcaShield clearance b (default: the shield's)")


def _shield_from_args(parser: argparse.ArgumentParser, args):
    """The ShieldConfig the arguments ask for, or None with --no-shield; an error for shield
    settings given with --no-shield (they would be ignored)."""
    from swarm_cov_env.config import ShieldConfig

    given = {"--safety-buffer": args.safety_buffer, "--others": getattr(args, "others", None)}
    given = {k: v for k, v in given.items() if v is not None}
    if getattr(args, "no_shield", False):
        if given or args.shield != "default":
            parser.error(f"{', '.join(sorted(given) or ['--shield'])} set the shield, which --no-shield turns off")
        return None
    shield = ShieldConfig.thesis() if args.shield == "thesis" else ShieldConfig()
    if args.safety_buffer is not None:
        shield = shield.replace(safety_buffer=args.safety_buffer)
    if getattr(args, "others", None) is not None:
        shield = shield.replace(others=args.others)
    return shield


def _write_episode(result, recording, out: Path, *, wind=None, animation: bool = True, ellipses=None,
                   dt: float, progress: bool = False) -> list[Path]:
    from swarm_cov_env.tools import figures

    out.mkdir(parents=True, exist_ok=True)
    summary = result.summary()
    (out / "metrics.json").write_text(json.dumps(summary, indent=2))
    written = [out / "metrics.json"]
    title = f"{result.scenario}, {'shielded' if result.shielded else 'no shield'}"
    written.append(figures.trajectory_panels(result, out / "trajectories.png", wind=wind, title=title,
                                             recording=recording, ellipses=ellipses))
    written.append(figures.timeseries_plot(recording.series(), out / "timeseries.png", dt=dt, title=title))
    written.append(figures.speed_plot(result, out / "speed.png", dt=dt))
    if animation:
        written.append(figures.animation(result, out / "animation.gif", wind=wind, recording=recording,
                                         ellipses=ellipses, title=title, dt=dt, progress=progress))
    return written


def _wind_callable(config):
    if config.wind.field == "none":
        return None
    from swarm_cov_env.kernels.wind import wind_field

    f = wind_field(config.wind.field, velocity=config.wind.velocity if config.wind.field == "uniform" else None)
    return lambda p: f(p, 0.0)


def _never(step) -> str:
    return "never" if step is None else str(step)


def _print_summary(summary: dict, written) -> None:
    print(
        f"{summary['scenario']} ({'shielded' if summary['shielded'] else 'no shield'}): "
        f"{summary['steps']} steps, collisions {summary['collisions']}, "
        f"min separation {summary['min_separation']:.3e}, "
        f"final coverage cost {[round(c, 4) for c in summary['final_coverage_cost']]}, "
        f"steps to converge {_never(summary['steps_to_converge'])}, to settle {_never(summary['steps_to_settle'])}, "
        f"fallback steps {summary['fallback_steps']}"
    )
    for path in written:
        print(f"  wrote {path}")


def _cmd_run(scenario: str, *, shield, steps, seed, out: Path, animation=True, ellipses=None, progress=True) -> int:
    from swarm_cov_env import scenarios
    from swarm_cov_env.tools.experiments import run_episode
    from swarm_cov_env.tools.figures import EpisodeRecorder

    config = scenarios.get(scenario)
    if ellipses and config.wind.is_calm:
        raise _ArgumentError(f"--ellipses: {scenario} has no wind, so there are no wind-error ellipses")
    started = time.perf_counter()
    recorder = EpisodeRecorder()
    bar = _step_bar(steps or config.max_cycles, progress)

    def observe(env, infos):
        recorder(env, infos)
        if bar is not None and len(recorder.infos) > 1:  # the first call is the reset
            bar.update(1)

    try:
        result = run_episode(config, shield=shield, seed=seed, steps=steps, observer=observe)
    finally:
        if bar is not None:
            bar.close()
    written = _write_episode(result, recorder, out, wind=_wind_callable(config), animation=animation,
                             ellipses=ellipses, dt=config.dt, progress=progress)
    _print_summary(result.summary(), written)
    print(f"  took {time.perf_counter() - started:.1f} s")
    return 0


class _ArgumentError(Exception):
    """An argument combination found wrong after parsing (main turns it into parser.error)."""


def _step_bar(total: int, enabled: bool):
    """A tqdm bar over the episode's steps (on stderr), or None."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=int(total), unit="step", desc="episode")


def _cmd_montecarlo(args, shield) -> int:
    from swarm_cov_env import scenarios
    from swarm_cov_env.tools import figures
    from swarm_cov_env.tools.experiments import monte_carlo

    config = scenarios.get(args.scenario)
    ray_settings = {}
    if args.backend == "ray":
        from swarm_cov_env.tools.experiments import RUNTIME_ENV_EXCLUDES

        ray_settings = {"address": args.address, "batch_size": args.batch_size}
        if args.ray_working_dir is not None:
            ray_settings["runtime_env"] = {"working_dir": str(args.ray_working_dir), "excludes": list(RUNTIME_ENV_EXCLUDES)}
    started = time.perf_counter()
    report = monte_carlo(
        config, args.reps, shield=shield, root_seed=args.seed, steps=args.steps,
        workers=args.workers, progress=not args.no_progress, backend=args.backend, **ray_settings,
    )
    report["backend"] = args.backend
    report["workers"] = args.workers
    report["seconds"] = round(time.perf_counter() - started, 2)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2))
    figure = args.figure or args.json.with_suffix(".png")
    import numpy as np

    swarm_ids = np.repeat(np.arange(config.n_swarms), [s.n_agents for s in config.swarms])
    regions = [s.start_region for s in config.swarms] if all(s.start_region for s in config.swarms) else None
    figures.montecarlo_plot(report, config.area, swarm_ids, figure, regions=regions, dt=config.dt)
    print(
        f"{report['scenario']} ({'shielded' if report['shielded'] else 'no shield'}), {report['reps']} reps: "
        f"collisions {report['collisions']} in {report['collision_episodes']} episodes, "
        f"min separation {report['min_separation']:.3e}, fallback steps {report['fallback_steps']}, "
        f"mean final coverage cost {[round(c, 4) for c in report['mean_final_coverage_cost']]}"
    )
    print(f"  wrote {args.json}\n  wrote {figure}\n  took {report['seconds']} s")
    return 0


def _note_identical_repetitions(scenario: str) -> None:
    from swarm_cov_env import scenarios

    config = scenarios.get(scenario)
    if all(s.starts is not None for s in config.swarms) and config.wind.is_calm:
        print(
            f"note: {scenario} has fixed starts and no wind, so every repetition is the same episode; "
            "random starts: thesis_montecarlo, thesis_montecarlo_wind",
            file=sys.stderr,
        )


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return _dispatch(parser, args)
    except _ArgumentError as error:
        parser.error(str(error))
    except OSError as error:  # an output folder or file that cannot be written
        parser.error(f"cannot write the output: {error.strerror or error} ({error.filename})")


def _dispatch(parser, args) -> int:
    if args.command == "demo":
        from swarm_cov_env.config import ShieldConfig

        return _cmd_run("thesis_wind", shield=ShieldConfig(), steps=None, seed=args.seed, out=args.out,
                        ellipses=args.ellipses, progress=not args.no_progress)
    shield = _shield_from_args(parser, args)
    if args.command == "montecarlo":
        _note_identical_repetitions(args.scenario)
    if args.command == "montecarlo" and args.backend == "local":
        given = [flag for flag, value in (("--address", args.address), ("--batch-size", args.batch_size),
                                          ("--ray-working-dir", args.ray_working_dir)) if value is not None]
        if given:
            parser.error(f"{', '.join(given)} only apply with --backend ray")
    if args.command == "run":
        return _cmd_run(args.scenario, shield=shield, steps=args.steps, seed=args.seed, out=args.out,
                        animation=not args.no_animation, ellipses=args.ellipses, progress=not args.no_progress)
    return _cmd_montecarlo(args, shield)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
