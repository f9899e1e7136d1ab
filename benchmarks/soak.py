"""Soak test: many shielded steps with random actions, rendering off and on, memory watched.

The ``thesis_wind`` scenario (8 agents, 1500-step episodes) under the default ``OrcaShield``,
uniform random actions in the action Box from a seeded generator, every episode reset when it
is truncated. Two runs in one process:

* rendering off: ``--steps`` shielded steps (default 100,000);
* rendering on (``render_mode="rgb_array"``): ``--render-steps`` steps (default 100,000),
  rendering every ``--render-every``-th step (default 100: a frame takes ~0.25 s, so a frame
  per step would take hours); the frame count and the time per frame are reported.

Reported per run: steps, episodes, steps/s, collision onsets (pairs), agent-steps in the
fallback (rate), repaired and saturated agent-steps, steps whose guarantee did not hold, and
the resident memory (``/proc/self/statm``) sampled every 1,000 steps: its growth after the
warm-up (the first ``--warmup`` steps) must stay under ``--max-growth-mb`` (10 MB).
Afterwards ``env.close()`` must free the renderer's figure: no matplotlib ``Figure`` left
alive (garbage-collected count) and, in ``"human"`` mode (headless Agg), no pyplot figure
number left (``matplotlib.pyplot.get_fignums()``).

    python benchmarks/soak.py [--steps 100000] [--render-steps 100000] [--render-every 100]
                              [--seed 0] [--json soak.json]

Prints a summary and writes JSON; exits 1 if a check fails.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time

import numpy as np

from _common import describe_machine  # noqa: E402  (benchmarks/_common.py, beside this script)

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mb() -> float:
    """Resident set size of this process in MiB, from /proc/self/statm."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE / 2**20


def live_figures() -> int:
    """matplotlib Figure objects still alive after a full garbage collection."""
    from matplotlib.figure import Figure

    gc.collect()
    return sum(isinstance(o, Figure) for o in gc.get_objects())


def soak(steps: int, seed: int, render_every: int | None, warmup: int) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    from swarm_cov_env import multiswarm_coverage_v0 as msc
    from swarm_cov_env.wrappers import OrcaShield

    render_mode = "rgb_array" if render_every else None
    env = OrcaShield(msc.parallel_env(scenario="thesis_wind", render_mode=render_mode))
    base = env.unwrapped
    agents = list(env.possible_agents)
    low = np.stack([env.action_space(a).low for a in agents]).astype(np.float64)
    high = np.stack([env.action_space(a).high for a in agents]).astype(np.float64)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)

    totals = dict(collision_onsets=0, fallback=0, repaired=0, saturated=0, guarantee_violated_steps=0, contact_steps=0)
    min_separation = np.inf
    episodes, frames, frame_time = 1, 0, 0.0
    samples = []  # (step, rss MiB)

    def close_episode():
        nonlocal min_separation
        m, w = env.shield_metrics, base.metrics
        totals["fallback"] += m["fallback_steps"]
        totals["repaired"] += m["repaired_steps"]
        totals["saturated"] += m["saturated_steps"]
        totals["guarantee_violated_steps"] += m["guarantee_violated_steps"]
        totals["collision_onsets"] += w["collisions"]
        totals["contact_steps"] += w["contact_steps"]
        min_separation = min(min_separation, w["min_separation"])

    start = time.perf_counter()
    for k in range(1, steps + 1):
        if not env.agents:
            close_episode()
            env.reset()
            episodes += 1
        u = rng.uniform(low, high)
        env.step(dict(zip(agents, u)))
        if render_every and k % render_every == 0:
            t0 = time.perf_counter()
            frame = env.render()
            frame_time += time.perf_counter() - t0
            frames += 1
            assert frame.ndim == 3 and frame.shape[2] == 3
        if k % 1000 == 0 or k == warmup:
            samples.append((k, rss_mb()))
    close_episode()
    elapsed = time.perf_counter() - start

    figures_open = live_figures()
    env.close()
    figures_after_close = live_figures()
    agent_steps = steps * len(agents)
    after = [(k, r) for k, r in samples if k >= warmup]
    base_rss = after[0][1]
    ks, rs = np.array(after, dtype=float).T if len(after) > 1 else (np.array([0.0]), np.array([base_rss]))
    slope = float(np.polyfit(ks, rs, 1)[0]) * 100_000 if len(after) > 2 else 0.0
    return dict(
        render_every=render_every,
        steps=steps,
        episodes=episodes,
        agents=len(agents),
        seconds=round(elapsed, 2),
        steps_per_second=round(steps / elapsed, 1),
        frames=frames,
        seconds_per_frame=round(frame_time / frames, 4) if frames else None,
        collision_onsets=totals["collision_onsets"],
        contact_steps=totals["contact_steps"],
        min_separation=float(min_separation),
        fallback_agent_steps=totals["fallback"],
        fallback_rate=totals["fallback"] / agent_steps,
        repaired_agent_steps=totals["repaired"],
        saturated_agent_steps=totals["saturated"],
        guarantee_violated_steps=totals["guarantee_violated_steps"],
        rss_mb_at_warmup=round(base_rss, 2),
        rss_mb_final=round(samples[-1][1], 2),
        rss_growth_mb=round(max(r for _, r in after) - base_rss, 2),
        rss_slope_mb_per_100k_steps=round(slope, 3),
        rss_samples=[(k, round(r, 2)) for k, r in samples],
        live_figures_before_close=figures_open,
        live_figures_after_close=figures_after_close,
    )


def human_close_check(seed: int, frames: int = 5) -> dict:
    """``render_mode="human"`` on the headless Agg backend: pyplot figure numbers before and
    after ``env.close()``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from swarm_cov_env import multiswarm_coverage_v0 as msc
    from swarm_cov_env.wrappers import OrcaShield

    before = len(plt.get_fignums())
    env = OrcaShield(msc.parallel_env(scenario="thesis_wind", render_mode="human"))
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(frames):  # human mode renders inside every step
        env.step({a: rng.uniform(env.action_space(a).low, env.action_space(a).high) for a in env.agents})
    during = len(plt.get_fignums())
    env.close()
    after = len(plt.get_fignums())
    return dict(fignums_before=before, fignums_while_rendering=during, fignums_after_close=after,
                live_figures_after_close=live_figures())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000, help="shielded steps without rendering")
    parser.add_argument("--render-steps", type=int, default=100_000, help="shielded steps with rgb_array rendering")
    parser.add_argument("--render-every", type=int, default=100, help="render every k-th step of the render run")
    parser.add_argument("--warmup", type=int, default=5_000, help="steps before the memory baseline")
    parser.add_argument("--max-growth-mb", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default="soak.json", help="where to write the results")
    args = parser.parse_args(argv)
    if min(args.steps, args.render_steps, args.render_every, args.warmup) < 1:
        parser.error("--steps, --render-steps, --render-every and --warmup must be >= 1")
    if args.warmup >= min(args.steps, args.render_steps):
        parser.error("--warmup must be smaller than --steps and --render-steps")

    result = dict(machine=describe_machine(), seed=args.seed, scenario="thesis_wind", shield="ShieldConfig()",
                  command=" ".join(["python", "benchmarks/soak.py", *(argv if argv is not None else sys.argv[1:])]))
    result["render_off"] = soak(args.steps, args.seed, None, args.warmup)
    result["render_on"] = soak(args.render_steps, args.seed, args.render_every, args.warmup)
    result["human_close"] = human_close_check(args.seed)

    failures = []
    for name in ("render_off", "render_on"):
        r = result[name]
        if r["rss_growth_mb"] >= args.max_growth_mb:
            failures.append(f"{name}: resident memory grew {r['rss_growth_mb']} MB after warm-up")
        if r["live_figures_after_close"]:
            failures.append(f"{name}: {r['live_figures_after_close']} matplotlib figure(s) alive after env.close()")
    h = result["human_close"]
    if h["fignums_after_close"] != h["fignums_before"]:
        failures.append(f"human mode: {h['fignums_after_close']} pyplot figure(s) open after env.close()")
    result["failures"] = failures

    for name in ("render_off", "render_on"):
        r = result[name]
        rendering = f"a frame every {r['render_every']} steps ({r['frames']} frames, {r['seconds_per_frame']} s each)" \
            if r["render_every"] else "off"
        print(f"{name}: {r['steps']} steps, {r['episodes']} episodes, rendering {rendering}, "
              f"{r['seconds']} s ({r['steps_per_second']} steps/s)")
        print(f"  collision onsets {r['collision_onsets']}, contact pair-steps {r['contact_steps']}, "
              f"smallest clearance {r['min_separation']:.4g}")
        print(f"  fallback {r['fallback_agent_steps']} agent-steps ({100 * r['fallback_rate']:.4f} %), "
              f"repaired {r['repaired_agent_steps']}, saturated {r['saturated_agent_steps']}, "
              f"steps without the guarantee {r['guarantee_violated_steps']}")
        print(f"  RSS {r['rss_mb_at_warmup']} MB after {args.warmup} warm-up steps, {r['rss_mb_final']} MB at the end: "
              f"growth {r['rss_growth_mb']} MB (fit {r['rss_slope_mb_per_100k_steps']} MB per 100k steps)")
        print(f"  live matplotlib figures before / after env.close(): {r['live_figures_before_close']} / "
              f"{r['live_figures_after_close']}")
    print(f"human mode (Agg): pyplot figures before {h['fignums_before']}, while rendering "
          f"{h['fignums_while_rendering']}, after env.close() {h['fignums_after_close']}")
    print(result["machine"])
    print("PASS" if not failures else "FAIL:\n  " + "\n  ".join(failures))
    with open(args.json, "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {args.json}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
