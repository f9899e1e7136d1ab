"""The historical import path of :mod:`swarm_cov_env.core.world` (this module is that module)."""

import sys

from swarm_cov_env.core import world

sys.modules[__name__] = world
