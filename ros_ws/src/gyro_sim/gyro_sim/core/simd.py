"""Three LLVM-level helpers for the SIMD stepping kernel (numba intrinsics, each one instruction or none).

- :func:`float_to_bits` and :func:`bits_to_float` reinterpret a float64 as uint64 and back (a register
  move), which the vectorisable logarithm of :mod:`gyro_sim.core.random_streams` needs.
- :func:`prefer_wide_vectors` marks the function it is called in with ``"prefer-vector-width"="512"``.
  LLVM's x86 tuning prefers 256-bit vectors even on AVX-512 machines (old Skylake-SP clock penalties);
  for the kernel's long runs of multiply-adds the 512-bit registers are 1.5 times faster on this
  project's machines. On CPUs without AVX-512 the attribute changes nothing.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

__all__ = ["bits_to_float", "float_to_bits", "prefer_wide_vectors"]

WIDE_VECTOR_ATTRIBUTE = '"prefer-vector-width"="512"'


@intrinsic
def float_to_bits(typingctx, value):  # type: ignore[no-untyped-def]
    """The IEEE-754 bits of a float64 as uint64."""
    if not isinstance(value, types.Float) or value.bitwidth != 64:
        return None

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.bitcast(args[0], ir.IntType(64))

    return types.uint64(types.float64), codegen


@intrinsic
def bits_to_float(typingctx, bits):  # type: ignore[no-untyped-def]
    """The float64 whose IEEE-754 bits are ``bits`` (uint64)."""
    if not isinstance(bits, types.Integer) or bits.bitwidth != 64:
        return None

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(bits), codegen


@intrinsic
def prefer_wide_vectors(typingctx):  # type: ignore[no-untyped-def]
    """Let LLVM vectorise the calling function with 512-bit registers (no code is emitted)."""

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        attributes = builder.function.attributes
        # llvmlite's AttributeSet accepts only the attributes it knows by name; string attributes are
        # valid LLVM IR and it prints the set's members verbatim, so add it to the underlying set.
        if isinstance(attributes, set):
            set.add(attributes, WIDE_VECTOR_ATTRIBUTE)
        return context.get_dummy_value()

    return types.none(), codegen
