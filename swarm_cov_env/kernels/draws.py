"""Uniform draws inside compiled code, from the caller's numpy bit generator (thesis section 4.2).

The world's randomness is the env's ``np_random`` (Gymnasium's convention): every draw the
compiled step makes is a ``next_double`` of that generator's own bit generator, called through
its C function pointer (:func:`bit_generator_addresses`), so that the compiled step draws
exactly the doubles ``Generator.random`` would draw, in the same order, for any numpy bit
generator (PCG64, MT19937, Philox, SFC64). The generator's Python lock is not taken: the env's
generator is the env's own.
"""

from __future__ import annotations

import ctypes
import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

__all__ = ["bit_generator_addresses", "next_double", "draw_uniforms", "disc_from_uniforms", "unit_disc_in_place", "draw_unit_disc"]


@intrinsic
def next_double(typingctx, function, state):  # pragma: no cover - compiled
    """``next_double(state)`` of a numpy bit generator, both given as integer addresses (its
    ``ctypes.next_double`` and ``ctypes.state_address``): the next double in [0, 1)."""
    sig = types.float64(types.intp, types.intp)

    def codegen(context, builder, signature, args):
        address, state_address = args
        byte_pointer = ir.IntType(8).as_pointer()
        kind = ir.FunctionType(ir.DoubleType(), [byte_pointer])
        return builder.call(builder.inttoptr(address, kind.as_pointer()), [builder.inttoptr(state_address, byte_pointer)])

    return sig, codegen


def bit_generator_addresses(generator) -> tuple[int, int]:
    """(next_double, state) of a numpy ``Generator``'s bit generator as the integers the
    compiled step takes; valid while the bit generator lives.

    Raises ValueError for anything but a ``numpy.random.Generator`` (the env's ``np_random``
    is one; a legacy ``RandomState`` has no public bit generator).
    """
    if not isinstance(generator, np.random.Generator):
        raise ValueError(
            f"the env's np_random must be a numpy.random.Generator, got {type(generator).__name__}; "
            "seed it with env.reset(seed=...) or set np.random.default_rng(...)"
        )
    handles = generator.bit_generator.ctypes
    return ctypes.cast(handles.next_double, ctypes.c_void_p).value, handles.state_address


@njit(cache=True)
def draw_uniforms(rng, out):  # pragma: no cover - jitted
    """Fill the (m, 2) array ``out`` row by row with the doubles of ``rng`` ((2,) int64: the
    addresses of :func:`bit_generator_addresses`): ``Generator.random((m, 2))``'s values."""
    for i in range(out.shape[0]):
        out[i, 0] = next_double(rng[0], rng[1])
        out[i, 1] = next_double(rng[0], rng[1])


@njit(cache=True)
def disc_from_uniforms(u):  # pragma: no cover - jitted
    """Map (m, 2) uniforms in [0, 1) to the unit disc: radius sqrt(u0), angle 2 pi u1 (a new array)."""
    out = u.copy()
    unit_disc_in_place(out)
    return out


@njit(cache=True)
def unit_disc_in_place(u):  # pragma: no cover - jitted
    """:func:`disc_from_uniforms` in place."""
    for i in range(u.shape[0]):
        r = math.sqrt(u[i, 0])
        a = 2.0 * math.pi * u[i, 1]
        u[i, 0] = r * math.cos(a)
        u[i, 1] = r * math.sin(a)


@njit(cache=True)
def draw_unit_disc(rng, out):  # pragma: no cover - jitted
    """Points uniform in the unit disc into (m, 2) ``out``, from one (m, 2) draw of ``rng``
    (the per-episode bias directions beta of (4.9))."""
    draw_uniforms(rng, out)
    unit_disc_in_place(out)
