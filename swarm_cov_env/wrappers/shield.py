"""OrcaShield's historical import path: this module is :mod:`swarm_cov_env.shield.wrapper`."""

import sys

from swarm_cov_env.shield import wrapper

sys.modules[__name__] = wrapper
