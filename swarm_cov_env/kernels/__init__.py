"""The compiled kernels of the world step: pure functions on arrays (no env, no state).

:data:`KERNEL_SOURCES` is the one list of the package's files that hold compiled kernels: the
numba cache is keyed by their content, and ``tests/test_layers.py`` checks that nothing in them
imports gymnasium, pettingzoo, matplotlib or a layer above.
"""

#: Package-relative paths (files, or folders of them) whose functions numba compiles.
KERNEL_SOURCES = ("kernels", "geometry", "orca")
