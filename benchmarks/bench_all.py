"""Every figure of the scale targets in one run, each beside its peer from the same run.

    pip install -e ".[bench]"          # the peers: MPE (mpe2) and RVO2 (pyrvo)
    python benchmarks/bench_all.py [--out /tmp/bench_all]

Runs, one after the other in this process's Python, the benchmarks that measure them (each
prints its whole table, which goes into BENCHMARKS.md):

- ``bench_env.py`` (defaults): the shielded 8-agent ``thesis_wind`` step against MPE's
  ``simple_spread`` (N = 8), ratios taken round by round;
- ``bench_scale.py --rounds 3 --budget 2 --out OUT/scale``: the step, reset and peak memory at
  n = 8 ... 4096, the growth exponent, one swarm's cells against scipy's bare ``Voronoi``;
- ``bench_orca.py --repeats 3 --rounds 5``: ``safe_velocities`` and ``OrcaSolver.solve``
  against pyrvo (RVO2's C++) on RVO2's crowd layout and on 8 agents;
- ``bench_vector.py --sizes 1 256 --rounds 2``: the batched worlds' agent-steps per second and
  the memory per world.

Then it prints the targets, the figure measured and whether it is met. A figure whose peer is
not installed (MPE, pyrvo) is reported as not measured.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: (script, arguments) in the order they run; ``{out}`` is the --out folder.
RUNS = (
    ("bench_env.py", ()),
    ("bench_scale.py", ("--rounds", "3", "--budget", "2", "--out", "{out}/scale")),
    ("bench_orca.py", ("--repeats", "3", "--rounds", "5")),
    ("bench_vector.py", ("--sizes", "1", "256", "--rounds", "2")),
)


def _number(pattern: str, text: str) -> float | None:
    """The first group of ``pattern`` (a number, thousands commas allowed) in ``text``, or None."""
    match = re.search(pattern, text, flags=re.MULTILINE)
    return None if match is None else float(match.group(1).replace(",", ""))


def env_figures(text: str) -> dict:
    """``bench_env.py``'s default-shield ``thesis_wind`` ratio to MPE."""
    return {"env_ratio": _number(r"^swarm_cov_env thesis_wind \+ OrcaShield\(\) \(default\)\s+\d+\s+([\d.]+)x", text)}


def orca_figures(text: str) -> dict:
    """``bench_orca.py``'s crowd ratios to pyrvo (limits, exact culling) and the 8-agent
    ``OrcaSolver.solve`` time."""
    ratio = r"\s+[\d.]+\s+[\d.]+\s+[\d.]+x\s+([\d.]+)x"  # ms/call, us/agent, vs the C++ harness, vs pyrvo
    return {
        "orca_limits_ratio": _number(r"^neighbor_dist 2\.5, max_neighbors 10" + ratio, text),
        "orca_exact_ratio": _number(r"^exact culling \(= all pairs\)" + ratio, text),
        "orca_n8_us": _number(r"^OrcaSolver\.solve, thesis 8 agents, plain\s+([\d.]+) us/call", text),
    }


def vector_figures(text: str) -> dict:
    """``bench_vector.py``'s agent-steps per second at B = 256 and memory per batched world."""
    return {
        "vector_rate": _number(r"^B = 256\s+([\d,]+)", text),
        "vector_kb": _number(r"^memory per batched world .*: ([\d.]+) kB", text),
    }


def scale_figures(scale: dict) -> dict:
    """``bench_scale.py``'s ``scale.json``: the 10 x 100 step, the 4096-agent reset, step and
    peak memory, the growth exponent and one swarm of 1000's cells against scipy."""
    results = scale["results"]["this checkout"]
    cases = {c["case"]: c for c in results["cases"]}
    cells = results["cells"].get("1000")
    big = cases.get("8x512", {})
    return {
        "exponent": results.get("growth_exponent_512_4096"),
        "step_10x100_ms": cases["10x100"]["step_s"] * 1e3 if "10x100" in cases else None,
        "reset_4096_s": big.get("reset_s"),
        "step_4096_ms": big["step_s"] * 1e3 if big else None,
        "rss_4096_mb": big.get("peak_rss_mb"),
        "cells_ratio": cells["cells_moments_s"] / cells["scipy_voronoi_s"] if cells else None,
    }


#: (figure, key, target, met) rows of the summary, in the order of the scale targets.
TARGETS = (
    ("step-time growth exponent, 512 to 4096 agents", "exponent", "<= 1.2", lambda v: v <= 1.2),
    ("10 x 100 shielded step, ms", "step_10x100_ms", "<= 5", lambda v: v <= 5.0),
    ("4096 agents: reset, s", "reset_4096_s", "<= 0.3", lambda v: v <= 0.3),
    ("4096 agents: step, ms", "step_4096_ms", "<= 40", lambda v: v <= 40.0),
    ("4096 agents: peak RSS, MB", "rss_4096_mb", "<= 400", lambda v: v <= 400.0),
    ("one swarm of 1000, cells + moments vs scipy Voronoi", "cells_ratio", "<= 1.0x", lambda v: v <= 1.0),
    ("8-agent shielded thesis_wind step vs MPE simple_spread", "env_ratio", ">= 25x", lambda v: v >= 25.0),
    ("safe_velocities n = 1000, limits 2.5 / 10, vs pyrvo", "orca_limits_ratio", "<= 1.2x", lambda v: v <= 1.2),
    ("the same, exact culling", "orca_exact_ratio", "<= 3x", lambda v: v <= 3.0),
    ("8 agents, OrcaSolver.solve per call, us", "orca_n8_us", "<= 4", lambda v: v <= 4.0),
    ("batched shielded thesis_wind, B = 256, agent-steps/s", "vector_rate", ">= 400,000", lambda v: v >= 4e5),
    ("memory per batched world (8 agents), kB", "vector_kb", "<= 50", lambda v: v <= 50.0),
)


def summary(figures: dict) -> list[str]:
    """The summary table's lines: each target, its figure, and met / NOT MET / not measured."""
    lines = [f"{'figure':<56} {'measured':>12} {'target':>11}  verdict"]
    for label, key, target, met in TARGETS:
        value = figures.get(key)
        if value is None:
            lines.append(f"{label:<56} {'-':>12} {target:>11}  not measured")
        else:
            shown = f"{value:,.0f}" if value >= 1000 else f"{value:.3g}"
            lines.append(f"{label:<56} {shown:>12} {target:>11}  {'met' if met(value) else 'NOT MET'}")
    return lines


def _run(script: str, args: list[str]) -> str:
    """Run one benchmark script with this Python, echo its output, return it."""
    print(f"== {script} {' '.join(args)}", flush=True)
    done = subprocess.run([sys.executable, str(HERE / script), *args], cwd=HERE, capture_output=True, text=True)
    print(done.stdout, end="", flush=True)
    if done.returncode != 0:
        print(done.stderr, end="", file=sys.stderr)
        raise SystemExit(f"{script} failed with exit status {done.returncode}")
    return done.stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="/tmp/bench_all", help="folder for bench_scale's scale.json and scale.png")
    args = parser.parse_args()
    Path(args.out).mkdir(parents=True, exist_ok=True)
    figures: dict = {}
    outputs = {script: _run(script, [a.format(out=args.out) for a in script_args]) for script, script_args in RUNS}
    figures.update(env_figures(outputs["bench_env.py"]))
    figures.update(orca_figures(outputs["bench_orca.py"]))
    figures.update(vector_figures(outputs["bench_vector.py"]))
    figures.update(scale_figures(json.loads((Path(args.out) / "scale" / "scale.json").read_text())))
    print("\n== the scale targets, from the runs above")
    print("\n".join(summary(figures)))


if __name__ == "__main__":
    main()
