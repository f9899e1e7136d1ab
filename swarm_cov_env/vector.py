"""The historical import path of :mod:`swarm_cov_env.core.vector` (this module is that module)."""

import sys

from swarm_cov_env.core import vector

sys.modules[__name__] = vector
