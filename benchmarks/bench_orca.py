"""Speed of the ORCA shield ``swarm_cov_env.orca.safe_velocities`` (one core).

    python benchmarks/bench_orca.py [--repeats 5] [--n 1000] [--rounds 5]

Cases:

* thesis: the 8 agents of the thesis scenario (two swarms of four, r = 0.2,
  tau = dt = 0.01, every pair considered), unit preferred velocities in random directions,
  v_max = 1; plain, with the area lines, with the Example 4.1-sized wind ellipses, and the
  ``validate=False`` internal path; then the same three through ``OrcaSolver`` (constants
  prepared once, per-step arrays only, results in the solver's buffers) and, as the peer,
  pyrvo's ``do_step`` on the same 8 agents (every pair a neighbour). Microseconds per call
  including the Python overhead.
* crowd: n agents (default 1000), radius 0.5, packing fraction 0.35 (square side
  sqrt(n pi r^2 / 0.35)), non-overlapping random placement, |v_pref| = v_max = 1 in random
  directions, tau = 2, time step 0.25; RVO2-style limits (neighbor_dist 2.5,
  max_neighbors 10, with the dropped-pair report) and the exact mode (every pair that can
  bind, identical to all pairs). Microseconds per agent-step.
* peer: if the PyPI package ``pyrvo`` (Python bindings of the RVO2 C++ library; ``.[bench]``) is installed,
  ``RVOSimulator.do_step`` on the same crowd layout and parameters (state reset outside the
  timed region, so only the library's step is timed).
* peer builds: ``--peer-path DIR`` (repeatable) times, beside the installed wheel and in the
  same interleaved rounds, a pyrvo built elsewhere and installed into DIR, e.g. by
  ``benchmarks/build_rvo2_optimised.sh DIR`` (pyrvo's sdist built with -O3 -DNDEBUG; ``--lto``
  adds RVO2's interprocedural optimisation). Each build runs in a Python process of its own
  (``--peer-worker``), the same ``bench_pyrvo`` on the same positions sent to it: every build's
  libRVO has the soname libRVO.so.0, so a second build imported into one process would bind the
  first build's library. Adds, per build, its rows and the ratios of ours to it; without
  ``--peer-path`` the output is as before.

Reference: RVO2's C++ step on the crowd case was measured at 1.06 us per agent-step on the
project machine; the target is at most 3x that (3.2 us per agent-step).
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from _common import describe_machine, seconds_per_call  # noqa: E402  (benchmarks/_common.py, beside this script)

from swarm_cov_env.orca import OrcaSolver, safe_velocities  # noqa: E402

RVO2_CPP_US_PER_AGENT = 1.06

THESIS_AREA = np.array([(1, 0), (6, 0), (8, 5), (5, 8), (0, 4)], dtype=np.float64)
THESIS_POSITIONS = np.array(
    [(2, 1), (2, 1.5), (2.5, 1), (2.5, 1.5), (5, 6), (5, 6.5), (5.5, 6), (5.5, 6.5)],
    dtype=np.float64,
)




def unit_directions(rng, n):
    th = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack((np.cos(th), np.sin(th)))


def crowd_layout(n, radius=0.5, packing=0.35, seed=1):
    """Non-overlapping uniform random placement (dart throwing on a cell grid)."""
    rng = np.random.default_rng(seed)
    side = np.sqrt(n * np.pi * radius**2 / packing)
    cell = 2 * radius
    m = int(np.ceil(side / cell))
    grid = {}
    pts = []
    while len(pts) < n:
        p = rng.uniform(radius, side - radius, 2)
        gx, gy = int(p[0] / cell), int(p[1] / cell)
        ok = True
        for ux in range(max(0, gx - 1), min(m, gx + 2)):
            for uy in range(max(0, gy - 1), min(m, gy + 2)):
                for q in grid.get((ux, uy), ()):
                    if (p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 < (2 * radius) ** 2:
                        ok = False
        if ok:
            pts.append(p)
            grid.setdefault((gx, gy), []).append(p)
    return np.array(pts), unit_directions(rng, n), side


def bench_thesis(repeats, peers=()):
    rng = np.random.default_rng(0)
    n = 8
    x = THESIS_POSITIONS.copy()
    r = np.full(n, 0.2)
    v = unit_directions(rng, n)
    vmax = np.ones(n)
    # Example 4.1 sizes: a1 = 0.05 |v_d| / 2, a2 = 0.02 |v_d| / 2 with |v_d| ~ 0.5
    S = np.tile(np.diag([0.0125**2, 0.005**2]), (n, 1, 1))
    kw = dict(time_horizon=0.01, time_step=0.01)
    rows = []
    for label, extra in [
        ("thesis 8 agents, plain", {}),
        ("thesis 8 agents, + area", dict(area=THESIS_AREA)),
        ("thesis 8 agents, + area + uncertainty", dict(area=THESIS_AREA, uncertainty=S)),
        ("thesis 8 agents, + area + uncertainty, validate=False",
         dict(area=THESIS_AREA, uncertainty=S, validate=False)),
    ]:
        t = seconds_per_call(lambda: safe_velocities(x, r, v, vmax, **kw, **extra), repeats)
        rows.append((label, t * 1e6, "us/call"))
    for label, fixed, step in [
        ("OrcaSolver.solve, thesis 8 agents, plain", {}, {}),
        ("OrcaSolver.solve, thesis 8 agents, + area", dict(area=THESIS_AREA), {}),
        ("OrcaSolver.solve, thesis 8 agents, + area + uncertainty", dict(area=THESIS_AREA), dict(uncertainty=S)),
    ]:
        solver = OrcaSolver(r, vmax, **kw, **fixed)
        t = seconds_per_call(lambda: solver.solve(x, v, **step), repeats)
        rows.append((label, t * 1e6, "us/call"))
    peer_kw = dict(time_step=0.01, neighbor_dist=100.0, max_neighbors=n - 1, time_horizon=0.01, radius=0.2, steps=2000)
    peer = bench_pyrvo(x, v, repeats, **peer_kw)
    if peer is not None:
        rows.append(("pyrvo RVOSimulator.do_step, thesis 8 agents (peer, C++)", peer * 1e6, "us/call"))
    for k, build in enumerate(peers, 1):
        rows.append((f"pyrvo do_step, thesis 8 agents, peer build [{k}]", build.seconds(x, v, repeats, **peer_kw) * 1e6,
                     "us/call"))
    return rows


def bench_crowd(n, repeats, rounds, peers=()):
    """The crowd's two modes and pyrvo, measured in ``rounds`` interleaved rounds (each mode
    best of ``repeats`` within a round), so that a slower stretch of a shared machine hits all
    three: per mode the rounds' times, and the result of the last call. Each of ``peers`` (the
    ``--peer-path`` builds) is timed in the same rounds, after the wheel, under ``peer [k]``."""
    x, v, _ = crowd_layout(n)
    r = np.full(n, 0.5)
    vmax = np.ones(n)
    kw = dict(time_horizon=2.0, time_step=0.25)
    calls = {
        "limits": lambda: safe_velocities(x, r, v, vmax, neighbor_dist=2.5, max_neighbors=10, **kw),
        "exact": lambda: safe_velocities(x, r, v, vmax, **kw),
    }
    times = {key: [] for key in (*calls, "pyrvo", *(f"peer [{k}]" for k in range(1, len(peers) + 1)))}
    for _ in range(rounds):
        for key, call in calls.items():
            times[key].append(seconds_per_call(call, repeats, min_time=0.2))
        peer = bench_pyrvo(x, v, repeats)
        if peer is not None:
            times["pyrvo"].append(peer)
        for k, build in enumerate(peers, 1):
            times[f"peer [{k}]"].append(build.seconds(x, v, repeats))
    return {key: call() for key, call in calls.items()}, times


def bench_pyrvo(x, v, repeats, steps=20, time_step=0.25, neighbor_dist=2.5, max_neighbors=10, time_horizon=2.0,
                radius=0.5):
    """Seconds per ``do_step`` of pyrvo on positions x with velocities v (best of repeats), or
    None without pyrvo."""
    try:
        import pyrvo
    except ImportError:
        return None
    n = len(x)
    # RVOSimulator(timeStep, neighborDist, maxNeighbors, timeHorizon, timeHorizonObst, radius,
    #              maxSpeed, velocity)
    sim = pyrvo.RVOSimulator(time_step, neighbor_dist, max_neighbors, time_horizon, time_horizon, radius, 1.0,
                             pyrvo.Vector2(0.0, 0.0))
    for i in range(n):
        sim.add_agent(tuple(x[i]))
    pos = [tuple(p) for p in x]
    vel = [tuple(q) for q in v]
    best = np.inf
    for _ in range(repeats):
        total = 0.0
        for _ in range(steps):
            for i in range(n):
                sim.set_agent_position(i, pos[i])
                sim.set_agent_velocity(i, vel[i])
                sim.set_agent_pref_velocity(i, vel[i])
            t0 = time.perf_counter()
            sim.do_step()
            total += time.perf_counter() - t0
        best = min(best, total / steps)
    return best


def pyrvo_build():
    """Where the imported pyrvo lives: its package file, the libRVO this process mapped (from
    /proc/self/maps, None elsewhere) and the compiler recorded in that library's .comment."""
    import pyrvo

    library = None
    try:
        with open("/proc/self/maps") as f:
            library = next((line.split(None, 5)[5].strip() for line in f
                            if line.count(" ") >= 5 and "libRVO" in line.split(None, 5)[-1]), None)
    except OSError:
        pass
    compiler = None
    if library is not None:
        with open(library, "rb") as f:
            found = re.search(rb"(GCC: \([^)]*\) [0-9][^\x00]*|clang version [0-9][^\x00]*)", f.read())
        compiler = found and found.group(1).decode(errors="replace")
    return {"module": os.path.realpath(pyrvo.__file__), "library": library and os.path.realpath(library),
            "compiler": compiler}


def peer_worker(path: str) -> None:
    """``--peer-worker DIR``: import the pyrvo of DIR (first on sys.path), say which build it is,
    then answer each request line (positions, velocities, repeats, bench_pyrvo's keywords; JSON)
    with bench_pyrvo's seconds per do_step, one JSON line each, until stdin closes."""
    path = os.path.realpath(path)
    sys.path.insert(0, path)
    try:
        build = pyrvo_build()
    except ImportError as exc:
        print(json.dumps({"error": f"no pyrvo to import from {path}: {exc}"}), flush=True)
        return
    for what in ("module", "library"):
        if build[what] is not None and not build[what].startswith(path + os.sep):
            print(json.dumps({"error": f"pyrvo's {what} came from {build[what]}, not from {path}"}), flush=True)
            return
    print(json.dumps(build), flush=True)
    for line in sys.stdin:
        request = json.loads(line)
        seconds = bench_pyrvo(np.array(request["x"]), np.array(request["v"]), request["repeats"], **request["kw"])
        print(json.dumps({"seconds": seconds}), flush=True)


class PeerBuild:
    """A pyrvo build installed into a folder of its own (``--peer-path``), timed by
    ``bench_pyrvo`` in a Python process of its own (this script with ``--peer-worker``)."""

    def __init__(self, path: str):
        self.path = os.path.realpath(path)
        self.process = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--peer-worker", self.path],
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
        self.build = self._reply()

    def _reply(self) -> dict:
        for line in self.process.stdout:
            if line.startswith("{"):
                reply = json.loads(line)
                if "error" in reply:
                    raise SystemExit(f"--peer-path {self.path}: {reply['error']}")
                return reply
        raise SystemExit(f"--peer-path {self.path}: the peer's process ended (exit status {self.process.wait()})")

    def seconds(self, x, v, repeats, **kw) -> float:
        """Seconds per do_step of this build (bench_pyrvo's best of repeats) on positions x."""
        self.process.stdin.write(json.dumps({"x": x.tolist(), "v": v.tolist(), "repeats": repeats, "kw": kw}) + "\n")
        self.process.stdin.flush()
        return self._reply()["seconds"]

    def close(self) -> None:
        self.process.stdin.close()
        self.process.wait()


def _build_line(name, build) -> str:
    return f"  {name:<8} {build['library'] or build['module']} ({build['compiler'] or 'compiler not recorded'})"


def _ratios(ours, theirs):
    """The per-round ratios ours / theirs (rounds of bench_crowd), or [] without theirs."""
    return [a / b for a, b in zip(ours, theirs)] if ours and theirs else []


def _ratio_cell(ours, theirs) -> str:
    """Median and range of the per-round ratios ours / theirs, or '-' without theirs."""
    ratios = _ratios(ours, theirs)
    if not ratios:
        return f"{'-':<19}"
    return f"{statistics.median(ratios):.2f}x {min(ratios):.2f}-{max(ratios):.2f}x".ljust(19)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds of the crowd's modes and pyrvo")
    ap.add_argument("--peer-path", action="append", default=[], metavar="DIR",
                    help="also time the pyrvo installed into DIR (e.g. by benchmarks/build_rvo2_optimised.sh DIR), "
                         "in a process of its own; repeatable")
    ap.add_argument("--peer-worker", metavar="DIR", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.peer_worker is not None:
        peer_worker(args.peer_worker)
        return

    peers = [PeerBuild(path) for path in args.peer_path]
    try:
        run(args, peers)
    finally:
        for build in peers:
            build.close()


def run(args, peers) -> None:
    print(f"machine: {describe_machine()}")
    print(f"NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']}")
    if peers:
        print("pyrvo builds (the wheel in this process; each --peer-path build in a process of its own):")
        try:
            print(_build_line("wheel", pyrvo_build()))
        except ImportError:
            print(f"  {'wheel':<8} not installed")
        for k, build in enumerate(peers, 1):
            print(_build_line(f"[{k}]", build.build))
    print()
    print(f"{'case':<58} {'time':>10}")
    thesis = bench_thesis(args.repeats, peers)
    for label, t, unit in thesis:
        print(f"{label:<58} {t:>7.2f} {unit}")
    print()
    if peers:
        thesis_t = {label: t for label, t, _ in thesis}
        columns = [("wheel", thesis_t.get("pyrvo RVOSimulator.do_step, thesis 8 agents (peer, C++)"))]
        columns += [(f"[{k}]", thesis_t[f"pyrvo do_step, thesis 8 agents, peer build [{k}]"])
                    for k in range(1, len(peers) + 1)]
        title = "8 agents, time / the build's do_step"
        print(f"{title:<44}" + "".join(f" {name:>9}" for name, _ in columns))
        for label, key in (("safe_velocities, plain", "thesis 8 agents, plain"),
                           ("OrcaSolver.solve, plain", "OrcaSolver.solve, thesis 8 agents, plain"),
                           ("the wheel's do_step", "pyrvo RVOSimulator.do_step, thesis 8 agents (peer, C++)")):
            ours = thesis_t.get(key)
            print(f"{label:<44}" + "".join(f" {ours / t:>8.2f}x" if ours and t else f" {'-':>9}" for _, t in columns))
        print()

    n = args.n
    results, times = bench_crowd(n, args.repeats, args.rounds, peers)
    peer = times["pyrvo"]
    print(f"crowd: n = {n}, r = 0.5, packing 0.35, |v_pref| = v_max = 1, tau = 2, dt = 0.25;"
          f" medians of {args.rounds} interleaved rounds, the ratio to pyrvo taken within each round")
    print(f"{'mode':<44} {'ms/call':>8} {'us/agent':>9} {'vs 1.06':>8} {'vs pyrvo':>9} {'(range)':>13}"
          f" {'fallback':>8} {'lines':>6} {'dropped':>8}")
    for key, label in (("limits", "neighbor_dist 2.5, max_neighbors 10"),
                       ("exact", "exact culling (= all pairs)")):
        t = statistics.median(times[key])
        res = results[key]
        per = t / n * 1e6
        if peer:
            ratios = [a / b for a, b in zip(times[key], peer)]
            vs_peer = f"{statistics.median(ratios):>8.2f}x {min(ratios):>5.2f}-{max(ratios):.2f}x"
        else:
            vs_peer = f"{'-':>9} {'':>13}"
        print(f"{label:<44} {t * 1e3:>8.3f} {per:>9.3f} {per / RVO2_CPP_US_PER_AGENT:>7.2f}x"
              f" {vs_peer} {int(res.fallback.sum()):>8d} {res.n_neighbors.mean():>6.2f}"
              f" {len(res.dropped_pairs):>8d}")
    if peer:
        t = statistics.median(peer)
        per = t / n * 1e6
        print(f"{'pyrvo RVOSimulator.do_step (peer, C++)':<44} {t * 1e3:>8.3f} {per:>9.3f}"
              f" {per / RVO2_CPP_US_PER_AGENT:>7.2f}x {1.0:>8.2f}x")
    else:
        print("pyrvo not installed: peer measurement skipped (pip install -e '.[bench]', which pins pyrvo 0.4.3)")
    if not peers:
        return
    for k in range(1, len(peers) + 1):  # the vs pyrvo column: this build's time / the wheel's, round by round
        own = times[f"peer [{k}]"]
        t = statistics.median(own)
        per = t / n * 1e6
        ratios = _ratios(own, peer)
        vs_peer = (f"{statistics.median(ratios):>8.2f}x {min(ratios):>5.2f}-{max(ratios):.2f}x" if ratios
                   else f"{'-':>9}")
        print(f"{f'pyrvo do_step, peer build [{k}]':<44} {t * 1e3:>8.3f} {per:>9.3f}"
              f" {per / RVO2_CPP_US_PER_AGENT:>7.2f}x {vs_peer}")
    print()
    columns = [("wheel", peer)] + [(f"[{k}]", times[f"peer [{k}]"]) for k in range(1, len(peers) + 1)]
    title = "crowd, time / the build's do_step"
    print(f"{title:<44}" + "".join(f" {name:<19}" for name, _ in columns).rstrip())
    for label, key in (("safe_velocities, limits 2.5 / 10", "limits"),
                       ("safe_velocities, exact culling", "exact"),
                       ("the wheel's do_step", "pyrvo")):
        print(f"{label:<44}" + "".join(f" {_ratio_cell(times[key], t)}" for _, t in columns).rstrip())


if __name__ == "__main__":
    main()
