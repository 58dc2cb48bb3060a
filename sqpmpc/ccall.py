"""Calls of C functions by address from compiled code.

A C function reached through ``ctypes`` or a numba ``cfunc`` has an address; passing the
address as a run-time integer, instead of the ctypes object, keeps the calling kernel
cacheable (numba will not cache code with addresses baked in). :func:`c_function` builds
the intrinsic for one C signature; its call takes the address and a tuple of arguments.
"""

from __future__ import annotations

import ctypes
import time
from functools import cache

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

_POINTER = ir.IntType(8).as_pointer()
#: Argument kinds: ``p`` a pointer passed as an integer address, ``l`` int64, ``i`` int32,
#: ``d`` double.
_LLVM = {"p": _POINTER, "l": ir.IntType(64), "i": ir.IntType(32), "d": ir.DoubleType()}


def c_function(kinds: str, returns_int: bool):
    """An intrinsic ``call(address, (args...))`` for the C signature ``kinds``.

    ``returns_int`` selects ``int32 f(...)`` (an OSQPInt exit flag) over ``void f(...)``.
    """

    def call(typingctx, address, args):
        if not isinstance(args, types.BaseTuple) or len(args) != len(kinds):
            return None
        signature = (types.int32 if returns_int else types.void)(address, args)

        def codegen(context, builder, sig, llargs):
            ret = ir.IntType(32) if returns_int else ir.VoidType()
            fnty = ir.FunctionType(ret, [_LLVM[k] for k in kinds])
            function = builder.inttoptr(llargs[0], fnty.as_pointer())
            values = []
            for kind, value, ty in zip(kinds, cgutils.unpack_tuple(builder, llargs[1]),
                                       sig.args[1].types, strict=True):
                if kind == "p":
                    values.append(builder.inttoptr(value, _POINTER))
                elif kind == "i" and ty.bitwidth != 32:
                    values.append(builder.trunc(value, _LLVM["i"]) if ty.bitwidth > 32
                                  else builder.sext(value, _LLVM["i"]))
                else:
                    values.append(value)
            result = builder.call(function, values)
            return result if returns_int else context.get_dummy_value()

        return signature, codegen

    # numba tells intrinsics apart by name: one name per C signature
    call.__name__ = call.__qualname__ = f"c_call_{kinds}_{'int' if returns_int else 'void'}"
    return intrinsic(call)


@cache
def monotonic_clock() -> int:
    """clock_gettime's address, if ``time.perf_counter`` reads its CLOCK_MONOTONIC; else 0.

    Compiled code reads the time through it (:func:`sqpmpc.kernel.monotonic`), on the
    clock of ``time.perf_counter``.
    """
    if time.get_clock_info("perf_counter").implementation != "clock_gettime(CLOCK_MONOTONIC)":
        return 0
    try:
        return ctypes.cast(ctypes.CDLL(None).clock_gettime, ctypes.c_void_p).value or 0
    except (OSError, AttributeError):
        return 0
