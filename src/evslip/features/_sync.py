"""Atomic loads and stores and a spin-wait hint for numba kernels that hand work between
threads (the two-thread e-Harris, :mod:`evslip.features.threads`).

numba has no atomics of its own: these emit LLVM's sequentially consistent ``load atomic`` /
``store atomic`` on one ``int64`` element of an array (a ``mov`` on x86-64, ``ldar`` / ``stlr``
on AArch64), and the CPU's spin-loop hint (``pause`` / ``yield``). Sequential consistency is
what the park / wake hand-shake needs (a store-then-load on each side, Dekker style); the data
published before a store (chunk, labels) is seen by the thread that loads it.
"""

from __future__ import annotations

import platform

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


def _element_pointer(context, builder, array_type, array, index):
    ary = context.make_array(array_type)(context, builder, array)
    return cgutils.get_item_pointer(context, builder, array_type, ary, [index])


def _is_int64_array(arr) -> bool:
    return isinstance(arr, types.Array) and arr.dtype == types.int64 and arr.ndim == 1


@intrinsic
def atomic_load(typingctx, arr, index):
    """``arr[index]`` read atomically (``arr``: 1-D int64)."""
    if not (_is_int64_array(arr) and isinstance(index, types.Integer)):
        return None
    sig = types.int64(arr, types.intp)

    def codegen(context, builder, signature, args):
        ptr = _element_pointer(context, builder, signature.args[0], args[0], args[1])
        return builder.load_atomic(ptr, "seq_cst", 8)

    return sig, codegen


@intrinsic
def atomic_store(typingctx, arr, index, value):
    """``arr[index] = value`` written atomically (``arr``: 1-D int64)."""
    if not (_is_int64_array(arr) and isinstance(index, types.Integer)
            and isinstance(value, types.Integer)):
        return None
    sig = types.void(arr, types.intp, types.int64)

    def codegen(context, builder, signature, args):
        ptr = _element_pointer(context, builder, signature.args[0], args[0], args[1])
        builder.store_atomic(args[2], ptr, "seq_cst", 8)
        return context.get_dummy_value()

    return sig, codegen


_MACHINE = platform.machine().lower()


@intrinsic
def cpu_relax(typingctx):
    """The spin-loop hint (x86 ``pause``, AArch64 ``yield``; nothing elsewhere). Through LLVM
    intrinsics: numba's JIT cannot assemble inline asm."""
    sig = types.void()

    def codegen(context, builder, signature, args):
        if _MACHINE in ("x86_64", "amd64", "i386", "i686"):
            fn = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(ir.VoidType(), []), "llvm.x86.sse2.pause")
            builder.call(fn, [])
        elif _MACHINE in ("aarch64", "arm64"):
            i32 = ir.IntType(32)
            fn = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(ir.VoidType(), [i32]), "llvm.aarch64.hint")
            builder.call(fn, [ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def atomic_cas(typingctx, arr, index, expected, value):
    """If ``arr[index] == expected``, set it to ``value``, atomically; returns whether it did
    (``arr``: 1-D int64)."""
    if not (_is_int64_array(arr) and isinstance(index, types.Integer)
            and isinstance(expected, types.Integer) and isinstance(value, types.Integer)):
        return None
    sig = types.boolean(arr, types.intp, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        ptr = _element_pointer(context, builder, signature.args[0], args[0], args[1])
        pair = builder.cmpxchg(ptr, args[2], args[3], "seq_cst", "seq_cst")
        return builder.extract_value(pair, 1)

    return sig, codegen
