"""How the shielded env scales with the number of agents, n = 8 ... 4096.

Each case is N swarms of m agents drawn uniformly in a square of side ``sqrt(5 n)`` (the
thesis's area per agent, about 5), radius 0.2, v_max = u_max = 1, dt = 0.01, a uniform wind
of (0.3, 0.1) with the default measurement error, under the default ``OrcaShield`` with
random actions. For every case and checkout it measures, in a fresh process pinned to one
core: the construction of the shielded env, ``reset(seed=...)``, ``step(actions)`` (median
of many), and the peak resident memory of the process. It also times one swarm of 1000 and
of 4000 agents' cells and moments (``swarm_cell_moments``) beside scipy's bare
``scipy.spatial.Voronoi`` on the same points.

Several checkouts can be measured in the same run, interleaved case by case and round by
round (medians over the rounds, and the fastest single call, the closest to an idle core), so
that a loaded machine affects them alike::

    python benchmarks/bench_scale.py --out /tmp/scale                     # this checkout
    git worktree add /tmp/old <commit>
    python benchmarks/bench_scale.py --out /tmp/scale --against /tmp/old  # and an older one

Writes ``scale.json`` and ``scale.png`` (log-log step time against n, with an n log n guide
line) into ``--out`` and prints a table.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time

CASES = ("2x4", "2x64", "2x256", "10x100", "8x512")
HERE = os.path.dirname(os.path.abspath(__file__))


# ----------------------------------------------------------------------------- child process


def _pin(core: int | None) -> None:
    if core is not None and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {core})
        except OSError:
            pass


def _config(n_swarms: int, per_swarm: int):
    from swarm_cov_env.config import EnvConfig, SwarmConfig, WindConfig

    n = n_swarms * per_swarm
    side = math.sqrt(5.0 * n)
    return EnvConfig(
        area=((0.0, 0.0), (side, 0.0), (side, side), (0.0, side)),
        swarms=tuple(SwarmConfig(n_agents=per_swarm, radius=0.2, max_speed=1.0) for _ in range(n_swarms)),
        wind=WindConfig(field="uniform", velocity=(0.3, 0.1)),
        dt=0.01,
        max_cycles=10**9,
        name=f"scale_{n_swarms}x{per_swarm}",
    )


def _build(config):
    from swarm_cov_env import multiswarm_coverage_v0 as msc
    from swarm_cov_env.wrappers import OrcaShield

    try:
        from swarm_cov_env.config import ShieldConfig

        return OrcaShield(msc.parallel_env(config=config), ShieldConfig())
    except ImportError:  # code from before ShieldConfig
        return OrcaShield(msc.parallel_env(config=config))


def _timed(fn, budget: float, least: int, most: int) -> tuple[list[float], list[float]]:
    """Wall-clock and CPU seconds (this process's, so time spent descheduled on a loaded
    machine is left out) of repeated calls."""
    times: list[float] = []
    cpu: list[float] = []
    t_end = time.perf_counter() + budget
    while len(times) < least or (len(times) < most and time.perf_counter() < t_end):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        cpu.append(time.process_time() - c0)
        times.append(time.perf_counter() - t0)
    return times, cpu


def child_case(case: str, budget: float) -> dict:
    import numpy as np

    n_swarms, per_swarm = (int(v) for v in case.split("x"))
    _build(_config(2, 4)).reset(seed=0)  # load the compiled kernels first
    t0 = time.perf_counter()
    env = _build(_config(n_swarms, per_swarm))
    construct = time.perf_counter() - t0
    seeds = iter(range(1, 10**6))
    resets, resets_cpu = _timed(lambda: env.reset(seed=next(seeds)), budget / 3, 3, 50)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    agents = env.possible_agents
    actions = [
        dict(zip(agents, rng.uniform(-1.0, 1.0, (len(agents), 2)).astype(np.float32))) for _ in range(16)
    ]
    count = iter(range(10**9))
    for _ in range(3):
        env.step(actions[next(count) % 16])
    steps, steps_cpu = _timed(lambda: env.step(actions[next(count) % 16]), budget, 5, 2000)
    import resource

    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB -> MiB (Linux)
    return {
        "n": n_swarms * per_swarm,
        "construct_s": construct,
        "reset_s": statistics.median(resets),
        "reset_min_s": min(resets),
        "reset_cpu_s": statistics.median(resets_cpu),
        "step_s": statistics.median(steps),
        "step_min_s": min(steps),
        "step_max_s": max(steps),
        "step_cpu_s": statistics.median(steps_cpu),
        "steps_timed": len(steps),
        "peak_rss_mb": rss,
    }


def child_cells(m: int, repeats: int) -> dict:
    import numpy as np
    from scipy.spatial import Voronoi

    from swarm_cov_env.geometry import swarm_cell_moments

    side = math.sqrt(5.0 * m)
    area = np.array([[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]])
    pts = np.random.default_rng(m).uniform(0.0, side, (m, 2))
    ids = np.zeros(m, dtype=np.int64)
    swarm_cell_moments(pts, ids, area)  # compile / load
    ours, theirs, ours_cpu, theirs_cpu = [], [], [], []
    for _ in range(repeats):  # interleaved, so that load affects both alike
        t0, c0 = time.perf_counter(), time.process_time()
        swarm_cell_moments(pts, ids, area)
        ours_cpu.append(time.process_time() - c0)
        ours.append(time.perf_counter() - t0)
        t0, c0 = time.perf_counter(), time.process_time()
        Voronoi(pts)
        theirs_cpu.append(time.process_time() - c0)
        theirs.append(time.perf_counter() - t0)
    return {"m": m, "cells_moments_s": statistics.median(ours), "scipy_voronoi_s": statistics.median(theirs),
            "cells_moments_min_s": min(ours), "scipy_voronoi_min_s": min(theirs),
            "cells_moments_cpu_s": statistics.median(ours_cpu), "scipy_voronoi_cpu_s": statistics.median(theirs_cpu)}


# ----------------------------------------------------------------------------- parent


def _run_child(checkout: str, args: list[str], core: int | None) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1",
               NUMBA_NUM_THREADS="1")
    cmd = [sys.executable, os.path.join(HERE, "bench_scale.py"), "--child", *args]
    if core is not None:
        cmd += ["--core", str(core)]
    out = subprocess.run(cmd, cwd=checkout, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"child {args} in {checkout} failed:\n{out.stderr[-4000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _exponent(ns, ts) -> float:
    xs = [math.log(n) for n in ns]
    ys = [math.log(t) for t in ts]
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)


def _plot(results: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for k, (label, rows) in enumerate(results.items()):
        ns = [r["n"] for r in rows]
        color = f"C{k}"
        ax.loglog(ns, [1e3 * r["step_cpu_s"] for r in rows], "o-", color=color, label=f"{label}: CPU time")
        ax.loglog(ns, [1e3 * r["step_s"] for r in rows], "s:", color=color, alpha=0.5, ms=4,
                  label=f"{label}: wall clock (loaded machine)")
    ref = next(iter(results.values()))
    n0, t0 = ref[-1]["n"], 1e3 * ref[-1]["step_cpu_s"]
    ns = [8 * 2**k for k in range(10)]
    guide = [t0 * (n * math.log(n)) / (n0 * math.log(n0)) for n in ns]
    ax.loglog(ns, guide, "k--", lw=1, label="n log n (through the first checkout's last point)")
    quad = [t0 * (n / n0) ** 2 for n in ns]
    ax.loglog(ns, quad, "k-.", lw=1, label="n$^2$ (through the same point)")
    ax.set_xlabel("agents n")
    ax.set_ylabel("median time per shielded step [ms]")
    ax.set_ylim(min(1e3 * r["step_cpu_s"] for rows in results.values() for r in rows) / 3, None)
    ax.set_title("Shielded step, random actions, uniform wind, one core")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="scale_out", help="folder for scale.json and scale.png")
    p.add_argument("--cases", default=",".join(CASES), help="comma-separated NxM (swarms x agents)")
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds; medians are reported")
    p.add_argument("--budget", type=float, default=3.0, help="seconds of steps per case and round")
    p.add_argument("--against", action="append", default=[], help="another checkout to measure alike")
    p.add_argument("--core", type=int, default=None, help="core to pin the children to (default: last)")
    p.add_argument("--cells", default="1000,4000", help="one-swarm sizes for cells vs scipy ('' to skip)")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--case", help=argparse.SUPPRESS)
    p.add_argument("--cells-m", type=int, help=argparse.SUPPRESS)
    a = p.parse_args(argv)

    if a.child:
        sys.path.insert(0, os.getcwd())
        _pin(a.core)
        res = child_case(a.case, a.budget) if a.case else child_cells(a.cells_m, 15)
        print(json.dumps(res))
        return

    core = a.core
    if core is None and hasattr(os, "sched_getaffinity"):
        core = max(os.sched_getaffinity(0))
    checkouts = {"this checkout": os.getcwd(), **{os.path.basename(c.rstrip("/")) or c: c for c in a.against}}
    cases = [c for c in a.cases.split(",") if c]
    cell_sizes = [int(m) for m in a.cells.split(",") if m]
    raw: dict = {label: {c: [] for c in cases} for label in checkouts}
    cells_raw: dict = {label: {m: [] for m in cell_sizes} for label in checkouts}
    for rnd in range(a.rounds):
        for c in cases:
            for label, path in checkouts.items():
                r = _run_child(path, ["--case", c, "--budget", str(a.budget)], core)
                raw[label][c].append(r)
                print(f"round {rnd} {label:>14} {c:>7}: step {1e3 * r['step_s']:8.2f} ms  reset "
                      f"{1e3 * r['reset_s']:8.1f} ms  construct {r['construct_s']:6.2f} s  "
                      f"rss {r['peak_rss_mb']:6.0f} MB", flush=True)
        for m in cell_sizes:
            for label, path in checkouts.items():
                r = _run_child(path, ["--cells-m", str(m)], core)
                cells_raw[label][m].append(r)
                print(f"round {rnd} {label:>14} one swarm of {m}: cells+moments {1e3 * r['cells_moments_s']:7.2f} ms, "
                      f"scipy Voronoi {1e3 * r['scipy_voronoi_s']:7.2f} ms", flush=True)

    summary: dict = {}
    for label in checkouts:
        rows = []
        for c in cases:
            rs = raw[label][c]
            rows.append({"case": c, "n": rs[0]["n"], **{
                k: statistics.median(r[k] for r in rs)
                for k in ("construct_s", "reset_s", "step_s", "peak_rss_mb", "step_cpu_s", "reset_cpu_s")
            }, "step_min_s": min(r["step_min_s"] for r in rs), "reset_min_s": min(r["reset_min_s"] for r in rs),
                "step_max_s": max(r["step_max_s"] for r in rs)})
        big = [r for r in rows if 512 <= r["n"] <= 4096]
        cells = {str(m): {k: statistics.median(r[k] for r in cells_raw[label][m])
                          for k in ("cells_moments_s", "scipy_voronoi_s", "cells_moments_min_s", "scipy_voronoi_min_s",
                                    "cells_moments_cpu_s", "scipy_voronoi_cpu_s")}
                 for m in cell_sizes}
        summary[label] = {
            "cases": rows,
            "growth_exponent_512_4096": _exponent([r["n"] for r in big], [r["step_s"] for r in big]) if len(big) >= 2 else None,
            "growth_exponent_512_4096_min": (
                _exponent([r["n"] for r in big], [r["step_min_s"] for r in big]) if len(big) >= 2 else None
            ),
            "growth_exponent_512_4096_cpu": (
                _exponent([r["n"] for r in big], [r["step_cpu_s"] for r in big]) if len(big) >= 2 else None
            ),
            "cells": cells,
        }
    sys.path.insert(0, HERE)
    from _common import describe_machine

    report = {"machine": describe_machine(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "load_average": os.getloadavg(), "rounds": a.rounds, "pinned_core": core, "results": summary,
              "raw": raw, "cells_raw": {k: {str(m): v for m, v in d.items()} for k, d in cells_raw.items()}}
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "scale.json"), "w") as f:
        json.dump(report, f, indent=1)
    _plot({label: summary[label]["cases"] for label in checkouts}, os.path.join(a.out, "scale.png"))

    print(f"\n{report['machine']}; {report['date']}; load average {report['load_average']}; medians of {a.rounds} rounds")
    for label, s in summary.items():
        print(f"\n{label}:")
        print(f"{'case':>8} {'n':>5} {'step ms':>9} {'(cpu)':>8} {'(min)':>8} {'(max)':>9} {'reset ms':>9} "
              f"{'(cpu)':>8} {'(min)':>8} {'construct s':>12} {'peak RSS MB':>12}")
        for r in s["cases"]:
            print(f"{r['case']:>8} {r['n']:>5} {1e3 * r['step_s']:9.2f} {1e3 * r['step_cpu_s']:8.2f} "
                  f"{1e3 * r['step_min_s']:8.2f} {1e3 * r['step_max_s']:9.1f} {1e3 * r['reset_s']:9.1f} "
                  f"{1e3 * r['reset_cpu_s']:8.1f} {1e3 * r['reset_min_s']:8.1f} "
                  f"{r['construct_s']:12.2f} {r['peak_rss_mb']:12.0f}")
        if s["growth_exponent_512_4096"] is not None:
            print(f"step growth exponent, n = 512 ... 4096: {s['growth_exponent_512_4096']:.2f} (wall medians), "
                  f"{s['growth_exponent_512_4096_cpu']:.2f} (CPU medians), "
                  f"{s['growth_exponent_512_4096_min']:.2f} (fastest steps)")
        for m, c in s["cells"].items():
            print(f"one swarm of {m}: cells+moments {1e3 * c['cells_moments_s']:.2f} ms (min "
                  f"{1e3 * c['cells_moments_min_s']:.2f}), scipy Voronoi {1e3 * c['scipy_voronoi_s']:.2f} ms (min "
                  f"{1e3 * c['scipy_voronoi_min_s']:.2f}), ratio of medians {c['cells_moments_s'] / c['scipy_voronoi_s']:.2f}, "
                  f"CPU {1e3 * c['cells_moments_cpu_s']:.2f} vs {1e3 * c['scipy_voronoi_cpu_s']:.2f} ms, ratio "
                  f"{c['cells_moments_cpu_s'] / c['scipy_voronoi_cpu_s']:.2f}")


if __name__ == "__main__":
    main()
