"""The jamming suite: collision onsets and guarantee-void rates under squeezing policies.

Runs the worlds and policies of ``tests/jamming.py`` (random convex areas, some thin, 3-5
unequal swarms, thesis or uniform wind in every error mode, tau = dt and 3 dt; policies: one
common point, nearest rival, nearest corner, bang-bang, uniform random) under a shield and
prints a per-policy table.

    python examples/jamming_suite.py [--profile short|long|tier0|tier1|tier2] [--workers W]
        [--shield default|thesis] [--buffer B] [--no-repair] [--timing]
        [--position-error uniform|boundary|adversarial|all] [--position-radius RHO]
        [--ignore-position-error]

``--profile tier0`` (``tier1``, ``tier2``) runs the worlds of that scenario family's tier
(:func:`swarm_cov_env.scenarios.family`; their own winds, errors and densities) under the same
policies. ``--shield default`` is ``OrcaShield(env)`` as it comes (``ShieldConfig()``: joint repair on,
buffer 2 v_max dt); ``--shield thesis`` is ``ShieldConfig.thesis()`` (per-agent LP and RVO2's
fallback, no buffer). ``--buffer`` and ``--no-repair`` change one setting of either.
``--position-error`` gives the agents position estimates off by up to rho per swarm
(``--position-radius`` times 0.5, 1, 1.5 in turn; default 0.02), in one mode or in all three
in turn; ``--ignore-position-error`` runs the shield that takes the estimates as exact
(``OrcaShield(..., account_position_error=False)``, for comparison). ``--timing`` instead times :func:`swarm_cov_env.orca.repair.repair_jointly` on synthetic
jammed clusters of 2 to 200 agents.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from jamming import PROFILES, SuiteProfile, format_table, run_suite  # noqa: E402

from swarm_cov_env.config import ShieldConfig  # noqa: E402
from swarm_cov_env.orca import safe_velocities  # noqa: E402
from swarm_cov_env.orca.repair import repair_jointly  # noqa: E402
from swarm_cov_env.wrappers import OrcaShield  # noqa: E402


def shield_factory(env, time_horizon, config=None, account_position_error=True):
    """``OrcaShield(env, config)`` with the suite's horizon."""
    return OrcaShield(env, config or ShieldConfig(), time_horizon=time_horizon,
                      account_position_error=account_position_error)


def synthetic_cluster(rng, n, dt=0.01):
    """n agents packed on a jittered grid in a square that just holds them, every one heading
    for the middle at full speed, thesis-like wind and ellipses: one big jam."""
    side = int(np.ceil(np.sqrt(n)))
    r = 0.2
    spacing = 2 * r + 0.004
    x = np.array([(i % side, i // side) for i in range(n)], float) * spacing + r + 0.01
    x += rng.uniform(-1e-3, 1e-3, x.shape)
    L = side * spacing + 2 * r
    area = np.array([[0, 0], [L, 0], [L, L], [0, L]], float)
    centre = np.full(2, L / 2)
    d = centre - x
    prefs = d / np.maximum(np.linalg.norm(d, axis=1), 1e-12)[:, None]
    vmax = np.ones(n)
    v_hat = np.tile([0.3, 0.1], (n, 1))
    S = np.tile(np.diag([0.008 ** 2, 0.003 ** 2]), (n, 1, 1))
    return x, np.full(n, r), prefs, vmax, v_hat, np.full(n, 1.5), S, area


def timing(buffer, soft, sizes=(2, 5, 10, 20, 50, 100, 200), reps=5):
    rng = np.random.default_rng(0)
    print(f"{'agents':>6} {'clusters':>8} {'largest':>8} {'repaired':>9} {'time/call ms':>13}")
    for n in sizes:
        times = []
        for _ in range(reps):
            x, radii, prefs, vmax, v_hat, umax, S, area = synthetic_cluster(rng, n)
            kw = dict(time_horizon=0.01, time_step=0.01, uncertainty=S, area=area, actuator_centers=v_hat, safety_buffer=buffer)
            first = safe_velocities(x, radii, prefs, vmax, max_thrusts=umax, **kw)
            infeasible = first.fallback | first.saturated
            if not infeasible.any():
                infeasible[0] = True  # time the jam's cluster even where no LP failed
            t0 = time.perf_counter()
            rep = repair_jointly(x, radii, prefs, vmax, first.velocities, infeasible, max_thrusts=umax,
                                 fixed=first.saturated, soft=soft, **kw)
            times.append(time.perf_counter() - t0)
        print(f"{n:>6} {len(rep.cluster_sizes):>8} {rep.cluster_sizes.max(initial=0):>8} "
              f"{rep.repaired.sum():>9} {1e3 * np.median(times):>13.2f}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", choices=sorted(PROFILES), default="short")
    parser.add_argument("--worlds", type=int, default=None, help="override the profile's world count")
    parser.add_argument("--steps", type=int, default=None, help="override the profile's episode length")
    parser.add_argument("--shield", choices=("default", "thesis"), default="default",
                        help="ShieldConfig() or ShieldConfig.thesis()")
    parser.add_argument("--buffer", type=float, default=None, help="safety_buffer (default: the config's)")
    parser.add_argument("--no-repair", action="store_true", help="joint_repair=False")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--soft", choices=("hard_first", "penalty"), default="hard_first", help="--timing only")
    parser.add_argument("--horizons", type=float, nargs="+", default=None, help="tau / dt factors")
    parser.add_argument("--timing", action="store_true", help="time the kernel on synthetic clusters")
    parser.add_argument("--position-error", choices=("uniform", "boundary", "adversarial", "all"), default=None,
                        help="position estimates off by up to rho (default: exact positions)")
    parser.add_argument("--position-radius", type=float, default=0.02, help="rho scale (default 0.02)")
    parser.add_argument("--ignore-position-error", action="store_true",
                        help="the shield takes the estimates as exact (comparison)")
    args = parser.parse_args()
    if args.timing:
        timing(args.buffer or 0.0, args.soft)
        return
    p = PROFILES[args.profile]
    p = SuiteProfile(
        worlds=args.worlds or p.worlds, steps=args.steps or p.steps,
        horizon_factors=tuple(args.horizons) if args.horizons else p.horizon_factors, seed=p.seed,
        position_error=args.position_error, position_radius=args.position_radius, tier=p.tier,
    )
    config = ShieldConfig.thesis() if args.shield == "thesis" else ShieldConfig()
    if args.buffer is not None:
        config = config.replace(safety_buffer=args.buffer)
    if args.no_repair:
        config = config.replace(joint_repair=False)
    make = functools.partial(shield_factory, config=config, account_position_error=not args.ignore_position_error)
    t0 = time.perf_counter()
    totals = run_suite(make, p, workers=args.workers)
    position = "" if p.position_error is None else (
        f" position_error={p.position_error} rho={p.position_radius}"
        f"{' (ignored by the shield)' if args.ignore_position_error else ''}")
    print(f"{config} profile={args.profile} "
          f"worlds={p.worlds} steps={p.steps}{position} ({time.perf_counter() - t0:.0f} s)")
    print(format_table(totals))


if __name__ == "__main__":
    main()
