"""FlatInfos: every agent's infos as flat scalar keys, the same key set at reset and at every step."""

from __future__ import annotations

from pettingzoo.utils.wrappers import BaseParallelWrapper

from swarm_cov_env.shield.wrapper import SHIELD_REPORT_AT_RESET, OrcaShield

__all__ = ["FlatInfos"]


class FlatInfos(BaseParallelWrapper):
    """Flatten ``infos[a]`` into scalar entries with one key set for the whole episode.

    RL libraries that stack infos into tensors (TorchRL, for one) need scalars and a key set
    that does not change between reset and step. This wrapper turns

    - ``position`` and ``velocity`` ((2,) arrays) into ``position_x``, ``position_y``,
      ``velocity_x``, ``velocity_y``;
    - the shield's nested report ``shield`` into ``shield_<key>`` (``shield_intervened``,
      ``shield_correction``, ``shield_repaired``, ``shield_guarantee_holds``, ...), present
      already at reset with the values of a step in which nothing happened
      (:data:`~swarm_cov_env.shield.wrapper.SHIELD_REPORT_AT_RESET`);

    and keeps every other entry (bools, ints and floats) as it is. Wrap it outermost, over
    :class:`~swarm_cov_env.wrappers.OrcaShield` if there is one.
    """

    def __init__(self, env):
        super().__init__(env)
        self.metadata = env.metadata
        inner, shielded = env, False
        while True:
            shielded |= isinstance(inner, OrcaShield)
            if not hasattr(inner, "env"):
                break
            inner = inner.env
        self._shielded = shielded

    def reset(self, seed=None, options=None):
        observations, infos = self.env.reset(seed=seed, options=options)
        return observations, self._flatten(infos)

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        return observations, rewards, terminations, truncations, self._flatten(infos)

    def render(self, *args, **kwargs):
        return self.env.render()

    def _flatten(self, infos: dict) -> dict:
        return {a: self._flat(info) for a, info in infos.items()}

    def _flat(self, info: dict) -> dict:
        out = {}
        for key, value in info.items():
            if key == "shield":
                continue
            if key in ("position", "velocity", "position_estimate"):
                out[f"{key}_x"], out[f"{key}_y"] = float(value[0]), float(value[1])
            else:
                out[key] = value
        if self._shielded:
            report = info.get("shield", SHIELD_REPORT_AT_RESET)
            for key in SHIELD_REPORT_AT_RESET:
                out[f"shield_{key}"] = report[key]
        return out
