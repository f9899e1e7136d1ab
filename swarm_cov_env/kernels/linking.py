"""Compiled units called by address: each large kernel is compiled once, never re-linked.

numba links every compiled callee into its caller's module and optimises and generates machine
code for the whole linked module again, level by level: a kernel at the bottom of a call tree
seven levels deep is compiled seven times over (``docs/design.md``, "The cold start"). A
:class:`Unit` is a kernel with one fixed signature that the world step calls through its
native function pointer instead (numba's own calling convention, the call numba emits for any
compiled callee, but to an address passed in at run time): its code is compiled, optimised and
cached once, as an entry point of its own, and the step's module holds only the call.

The addresses are this process's (:func:`unit_addresses`, taken from each unit's dispatcher,
compiled or loaded from the cache on first use) and reach the compiled step as an int64 array
argument; nothing process-specific is ever frozen into cached machine code. A call site whose
argument types differ from the unit's signature by a layout or a dtype is a typing error, not a
crash. The numba cache is keyed by the content of every kernel file (:mod:`swarm_cov_env.kernels`),
so a caller and its units always come from the same sources.
"""

from __future__ import annotations

import numpy as np
from numba import types
from numba.core import cgutils
from numba.core.errors import TypingError
from numba.extending import intrinsic

from .cache import compile_lock

__all__ = ["Unit", "unit_addresses", "UNITS"]

#: Every unit, in the order of :func:`unit_addresses` (a unit's ``index`` is its position).
UNITS: list = []


class Unit:
    """A compiled kernel with one signature, called from compiled code by address.

    Args:
        name: the unit's name (for messages and its lock).
        dispatcher: the ``numba.njit`` function.
        argtypes: its numba argument types, exactly as every call site passes them.
        return_type: its numba return type.

    ``unit.call(units[unit.index], *args)`` inside compiled code calls it (``units`` the array
    of :func:`unit_addresses`); ``unit.address()`` compiles or loads it and returns the address.
    """

    def __init__(self, name: str, dispatcher, argtypes: tuple, return_type):
        self.name, self.dispatcher, self.argtypes = name, dispatcher, tuple(argtypes)
        #: Declared, so that a caller can be compiled before (or beside) the unit itself;
        #: :meth:`compile_result` checks it against what the unit compiles to.
        self.return_type = return_type
        self.index = len(UNITS)
        UNITS.append(self)
        self.call = _caller(self)

    def compile_result(self):
        """The dispatcher's compile result for the unit's signature: compiled, or loaded from the
        cache, once per process, under the unit's lock across processes."""
        cres = self.dispatcher.overloads.get(self.argtypes)
        if cres is None:
            with compile_lock(f"unit-{self.name}"):
                self.dispatcher.compile(self.argtypes)
            cres = self.dispatcher.overloads[self.argtypes]
            if cres.signature.return_type != self.return_type:
                raise TypeError(f"unit {self.name} returns {cres.signature.return_type}, declared {self.return_type}")
        return cres

    def address(self) -> int:
        """The address of the unit's native function in this process."""
        cres = self.compile_result()
        return cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name)


def _caller(unit: Unit):
    """The intrinsic ``call(address, *args)`` of a unit: a native call through the address."""

    @intrinsic
    def call(typingctx, address, *args):
        given = args[0].types if len(args) == 1 and isinstance(args[0], types.StarArgTuple) else tuple(args)
        if given != unit.argtypes:
            raise TypingError(f"unit {unit.name} takes {unit.argtypes}, got {given}")
        restype = unit.return_type
        signature = restype(address, types.StarArgTuple(given))

        def codegen(context, builder, sig, llargs):
            fnty = context.call_conv.get_function_type(restype, unit.argtypes)
            callee = builder.inttoptr(llargs[0], fnty.as_pointer())
            values = cgutils.unpack_tuple(builder, llargs[1], len(unit.argtypes))
            status, result = context.call_conv.call_function(builder, callee, restype, unit.argtypes, values)
            with cgutils.if_unlikely(builder, status.is_error):
                context.call_conv.return_status_propagate(builder, status)
            return result

        return signature, codegen

    call.__name__ = f"call_{unit.name}"
    return call


_ADDRESSES: list = [None]


def unit_addresses() -> np.ndarray:
    """(units,) int64: every unit's address in this process, in :data:`UNITS` order (made once)."""
    addresses = _ADDRESSES[0]
    if addresses is None or addresses.shape[0] != len(UNITS):
        # Writable, as warmup.STEP_SIGNATURE declares it: a read-only array is another numba type,
        # and the step would be compiled a second time for it.
        addresses = np.array([unit.address() for unit in UNITS], dtype=np.int64)
        _ADDRESSES[0] = addresses
    return addresses


# Numba types of the units' arguments.
F1, F2, F3 = types.float64[::1], types.float64[:, ::1], types.float64[:, :, ::1]
I1, I2, B1, B2 = types.int64[::1], types.int64[:, ::1], types.boolean[::1], types.boolean[:, ::1]
F32_2 = types.float32[:, ::1]
F, I = types.float64, types.int64
