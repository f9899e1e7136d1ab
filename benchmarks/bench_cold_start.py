"""Cold start: how long a new user waits for the first steps, from an empty numba cache.

    python benchmarks/bench_cold_start.py [--repeats 1] [--workers auto|1|2] [--profile]

Each measurement is a fresh interpreter with ``XDG_CACHE_HOME`` pointed at a new empty folder
(``NUMBA_CACHE_DIR`` unset), timed from the start of ``import swarm_cov_env`` (the interpreter's
own start-up is not counted):

- **shielded**: ``OrcaShield(msc.parallel_env(scenario="thesis_wind"))``, a reset and one step;
- **all three**: the bare env's first step, then the shielded env's, then a
  ``VectorMultiSwarmEnv`` of 4 shielded worlds' (cumulative times);
- **second copy**: the package copied to another folder (a second venv of the same checkout)
  takes its first shielded step on the cache the first run left;
- **warm**: the same script again on that cache.

``--workers`` sets ``SWARM_COV_COMPILE_WORKERS`` (``auto``: the package's default, the machine's
cores); ``--profile`` adds the compile time of each kernel (numba's compile events, own time:
nested compilations subtracted), the table of docs/design.md. Prints the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

from _common import describe_machine  # noqa: E402  (benchmarks/_common.py, beside this script)

PACKAGE = Path(__file__).resolve().parents[1] / "swarm_cov_env"

SCRIPT = textwrap.dedent("""
    import json, sys, time
    start = time.perf_counter()
    PROFILE = {profile}
    if PROFILE:
        import collections
        from numba.core import event
        stack, own = [], collections.defaultdict(float)
        class Listener(event.Listener):
            def on_start(self, ev):
                f = getattr(ev.data.get("dispatcher"), "py_func", None)
                stack.append([f"{{getattr(f, '__module__', '?')}}.{{getattr(f, '__qualname__', '?')}}", time.perf_counter(), 0.0])
            def on_end(self, ev):
                name, t0, child = stack.pop()
                dt = time.perf_counter() - t0
                own[name] += dt - child
                if stack:
                    stack[-1][2] += dt
        event.register("numba:compile", Listener())
    import numpy as np
    from swarm_cov_env import multiswarm_coverage_v0 as msc
    from swarm_cov_env.wrappers import OrcaShield
    out = {{"import": time.perf_counter() - start}}
    def first_step(env):
        env.reset(seed=0)
        env.step({{a: np.zeros(2, np.float32) for a in env.possible_agents}})
    for part in {parts}:
        if part == "bare":
            first_step(msc.parallel_env(scenario="thesis_wind"))
        elif part == "shielded":
            first_step(OrcaShield(msc.parallel_env(scenario="thesis_wind")))
        else:
            from swarm_cov_env.vector import VectorMultiSwarmEnv
            venv = VectorMultiSwarmEnv("thesis_wind", num_envs=4)
            venv.reset(seed=0)
            venv.step(np.zeros((4, 8, 2)))
        out[part] = time.perf_counter() - start
    if PROFILE:
        out["profile"] = sorted(own.items(), key=lambda kv: -kv[1])
    print(json.dumps(out))
""")


def run(parts, cache: Path, *, workers: str, profile: bool = False, pythonpath: str | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "NUMBA_CACHE_LOCATOR_CLASSES")}
    env["XDG_CACHE_HOME"] = str(cache)
    if workers != "auto":
        env["SWARM_COV_COMPILE_WORKERS"] = workers
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    code = SCRIPT.format(parts=list(parts), profile=profile)
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          cwd=pythonpath or None, timeout=3600)
    if done.returncode:
        raise RuntimeError(done.stderr[-3000:])
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--workers", default="auto", help="SWARM_COV_COMPILE_WORKERS: auto (default), 1, 2, ...")
    parser.add_argument("--profile", action="store_true", help="compile time of each kernel (numba's events)")
    args = parser.parse_args()
    print(describe_machine())
    rows = []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            shielded = run(["shielded"], tmp / "a", workers=args.workers, profile=args.profile)
            together = run(["bare", "shielded", "vector"], tmp / "b", workers=args.workers)
            copy = tmp / "copy"
            shutil.copytree(PACKAGE, copy / "swarm_cov_env", ignore=shutil.ignore_patterns("__pycache__"))
            second = run(["shielded"], tmp / "a", workers=args.workers, pythonpath=str(copy))
            warm = run(["shielded"], tmp / "a", workers=args.workers)
            rows.append((shielded, together, second, warm))
    print(f"\n{'run':<44}{'seconds':>10}")
    for shielded, together, second, warm in rows:
        print(f"{'import':<44}{shielded['import']:>10.2f}")
        print(f"{'first shielded step, empty cache':<44}{shielded['shielded']:>10.2f}")
        print(f"{'bare, then shielded, then batched (cumul.)':<44}"
              f"{together['bare']:>6.1f} {together['shielded']:>6.1f} {together['vector']:>6.1f}")
        print(f"{'second copy at another path, first step':<44}{second['shielded']:>10.2f}")
        print(f"{'warm, first shielded step':<44}{warm['shielded']:>10.2f}")
    if args.profile:
        profile = rows[-1][0]["profile"]
        total = sum(t for _, t in profile)
        print(f"\ncompile time by kernel (own seconds; {total:.1f} s in {len(profile)} functions):")
        for name, seconds in profile[:25]:
            print(f"{seconds:8.2f}  {name}")


if __name__ == "__main__":
    main()
