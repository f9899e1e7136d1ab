"""Reference policies: the thesis's coverage controller as a policy over observations (2.9), (2.13)-(2.14), (4.12).

:class:`LloydPolicy` is the thesis's controller: each agent heads for the centre of mass of its
own swarm's Voronoi cell, compensating the estimated wind. It reads only observations (the
centroid offset, cell mass and wind estimate entries), so it is a fair baseline for learned
policies; under :class:`~swarm_cov_env.wrappers.OrcaShield` it is the thesis's Algorithm 1
(calm) or Algorithm 2 (wind with uncertainty).
"""

from __future__ import annotations

import numpy as np

from swarm_cov_env.kernels.coverage import observation_commands

__all__ = ["LloydPolicy", "RandomPolicy"]


class LloydPolicy:
    """Lloyd's algorithm (2.9) or the energy-efficient law (2.13)-(2.14), with wind compensation (4.12).

    Args:
        env: the env (or any wrapper of it); gains, weights and actuator limits are read from
            its configuration, per agent.
        energy_efficient: True (default, the thesis's runs): k = M_V sqrt(s / r_e) (2.14);
            False: the swarm's plain Lloyd gain (``SwarmConfig.gain``, default sqrt(s / r_e)).

    Call it with a dict of observations (any subset of agents); it returns a dict of float32
    actions within each agent's actuator disc.
    """

    def __init__(self, env, energy_efficient: bool = True):
        base = env.unwrapped
        self.energy_efficient = bool(energy_efficient)
        self.agents = list(base.possible_agents)
        self._index = {a: i for i, a in enumerate(self.agents)}
        layout = dict(base.observation_layout)
        self._slices = dict(
            centroid_slice=layout["centroid_offset"], mass_slice=layout["cell_mass"], wind_slice=layout["wind_estimate"]
        )
        self._base = base  # its gains and limits are read at each call: a family's change per world
        self._obs_dim = base.observation_space(self.agents[0]).shape[0]

    def commands(self, agents, observations: np.ndarray) -> np.ndarray:
        """(m, 2) float32 control inputs u for ``agents`` from their stacked (m, d) observations
        (physical units; :meth:`__call__` returns actions, ``u / u_max`` with normalised actions)."""
        return self._commands(self._rows(agents), observations)

    def _rows(self, agents) -> np.ndarray:
        return np.fromiter((self._index[a] for a in agents), dtype=int, count=len(agents))

    def _commands(self, rows: np.ndarray, observations: np.ndarray) -> np.ndarray:
        base = self._base
        params = dict(lloyd_gains=base.lloyd_gains[rows], coverage_weights=base.coverage_weights[rows],
                      energy_weights=base.energy_weights[rows], max_thrusts=base.max_thrusts[rows])
        return observation_commands(observations, energy_efficient=self.energy_efficient, **self._slices, **params)

    def __call__(self, observations: dict) -> dict:
        unknown = [a for a in observations if a not in self._index]
        if unknown:
            raise ValueError(f"LloydPolicy: unknown agent(s) {unknown}; known: {self.agents}")
        if not observations:
            return {}
        agents = list(observations)
        obs = np.stack([np.asarray(observations[a]) for a in agents])
        if obs.ndim != 2 or obs.shape[1] != self._obs_dim:
            raise ValueError(f"LloydPolicy: observations must be ({self._obs_dim},) vectors, got shape {obs.shape[1:]}")
        rows = self._rows(agents)
        commands = self._commands(rows, obs)
        scales = getattr(self._base, "action_scales", None)  # normalised actions: u / u_max
        if scales is not None:
            commands = commands / scales.astype(np.float32)[rows, None]
            # float32 rounding of u / u_max may leave a saturated command a hair outside the unit
            # disc (the env would report it clipped): pulled back in, as the commands are.
            wide = np.einsum("ij,ij->i", commands.astype(np.float64), commands.astype(np.float64)) > 1.0
            if wide.any():
                commands[wide] = (commands[wide].astype(np.float64) * (1 - 1e-6)).astype(np.float32)
        return dict(zip(agents, commands))


class RandomPolicy:
    """Uniform random actions from each agent's action space, seeded (a baseline)."""

    def __init__(self, env, seed: int | None = None):
        self._spaces = {a: env.action_space(a) for a in env.possible_agents}
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        """Start the policy's stream anew from ``seed`` (None: leave it as it is)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)

    def __call__(self, observations: dict) -> dict:
        out = {}
        for a in observations:
            space = self._spaces[a]
            out[a] = self._rng.uniform(space.low, space.high).astype(space.dtype)
        return out
