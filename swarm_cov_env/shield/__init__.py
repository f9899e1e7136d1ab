"""The ORCA safety shield over the env (thesis Algorithms 1 and 2): :class:`OrcaShield`, and
:class:`ShieldPlan`, its settings resolved for a world (shared with the batched worlds)."""

from .plan import ACTUATOR_SIDES, RADIUS_MARGIN, ShieldPlan, ShieldPlans
from .wrapper import SHIELD_REPORT_AT_RESET, OrcaShield, apply_correction_penalty, known_apart, report_dicts

__all__ = ["OrcaShield", "ShieldPlan", "ShieldPlans", "SHIELD_REPORT_AT_RESET", "report_dicts", "known_apart",
           "apply_correction_penalty", "ACTUATOR_SIDES", "RADIUS_MARGIN"]
