"""Wrappers of the multi-swarm coverage env, one transform each.

- :class:`OrcaShield`: projects any proposed actions onto collision-free commands (thesis
  Algorithms 1 and 2), and reports every step whether its guarantee held.
- :class:`CoverageProgressReward`: rewards the decrease of the swarm's coverage cost.
- :class:`CorrectionPenalty`: subtracts ``lam ||u - u_prop||^2``, the shield's correction.
- :class:`FlatInfos`: infos as flat scalar keys, one key set at reset and every step.
- :class:`SafetyCost`: Safety-Gymnasium's six-tuple step, the per-agent cost beside the reward.
- :class:`SingleAgentEnv`: one learner as a ``gymnasium.Env``, the others driven by a policy.
"""

from swarm_cov_env.wrappers.flat_infos import FlatInfos
from swarm_cov_env.wrappers.rewards import CorrectionPenalty, CoverageProgressReward
from swarm_cov_env.wrappers.safety_cost import SafetyCost
from swarm_cov_env.shield.wrapper import OrcaShield
from swarm_cov_env.wrappers.single_agent import SingleAgentEnv

__all__ = ["OrcaShield", "CoverageProgressReward", "CorrectionPenalty", "FlatInfos", "SafetyCost", "SingleAgentEnv"]
