"""Scratch arrays of a fixed size on the kernel's stack, for the temporaries of the hot path.

``scratch(n)`` (float64, (n,)), ``scratch2(r, c)`` (float64, (r, c), C order) and
``scratch_int(n)`` (int64, (n,)) are ``np.empty`` of that shape, but the memory is a stack
slot of the compiled function that calls them, not a heap block of numba's runtime: a
hexapod step made tens of heap allocations (and frees) in its kernel call, and these are
most of them. The sizes must be integer constants of the source
(numba types them as literals); the contents start undefined, as ``np.empty``'s.

The array lives as long as the call of the function that made it: it must not be returned,
stored in another array's place, or kept in a container (no kernel does: they fill their
callers' arrays). It has no owner in numba's runtime (a null meminfo, which numba's
reference counting skips). Under ``NUMBA_DISABLE_JIT=1`` the three are ``np.empty``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np

from qpucm.kernels.jit import JIT_ENABLED


def _heap(n: int) -> np.ndarray:
    return np.empty(n)


def _heap2(r: int, c: int) -> np.ndarray:
    return np.empty((r, c))


def _heap_int(n: int) -> np.ndarray:
    return np.empty(n, dtype=np.int64)


#: The floats of the scratch that serves an array whose size is known only at run time
#: (``scratch(CAPACITY)[:n]`` when n <= CAPACITY, else the heap's): the joints' vectors and
#: matrices (nv rows or columns: 16 is the progress watch's joint capacity too) and the
#: lateral rows.
CAPACITY = 16 * 6

scratch: Callable[[int], np.ndarray] = _heap
scratch2: Callable[[int, int], np.ndarray] = _heap2
scratch_int: Callable[[int], np.ndarray] = _heap_int


def _stack_intrinsics() -> tuple[Any, Any, Any]:
    from numba.core import cgutils, types
    from numba.extending import intrinsic
    from numba.np.arrayobj import make_array, populate_array

    def literal_sizes(*sizes: Any) -> tuple[int, ...] | None:
        if not all(isinstance(s, types.IntegerLiteral) for s in sizes):
            return None
        values = tuple(int(s.literal_value) for s in sizes)
        return values if all(v > 0 for v in values) else None

    def on_stack(dtype: Any, shape: tuple[int, ...]) -> Any:
        """codegen of a C-order array of ``shape`` in an entry-block stack slot."""
        arrty = types.Array(dtype, len(shape), "C")

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            intp = lambda v: context.get_constant(types.intp, v)  # noqa: E731
            itemsize = context.get_abi_sizeof(context.get_data_type(dtype))
            count = int(np.prod(shape))
            data = cgutils.alloca_once(builder, context.get_data_type(dtype), size=count)
            strides = [itemsize * int(np.prod(shape[i + 1 :])) for i in range(len(shape))]
            ary = make_array(arrty)(context, builder)
            populate_array(
                ary, data=data, shape=[intp(s) for s in shape],
                strides=[intp(s) for s in strides], itemsize=intp(itemsize), meminfo=None,
            )  # fmt: skip
            return ary._getvalue()

        return arrty, codegen

    def typed(dtype: Any, size_types: tuple[Any, ...]) -> Any:
        """The intrinsic's signature and codegen for these size arguments (None: not
        integer constants > 0, which numba reports as a typing error)."""
        sizes = literal_sizes(*size_types)
        if sizes is None:
            return None
        arrty, codegen = on_stack(dtype, sizes)
        return arrty(*size_types), codegen

    def stack(typingctx: Any, n: Any) -> Any:
        return typed(types.float64, (n,))

    def stack2(typingctx: Any, r: Any, c: Any) -> Any:
        return typed(types.float64, (r, c))

    def stack_int(typingctx: Any, n: Any) -> Any:
        return typed(types.int64, (n,))

    return intrinsic(stack), intrinsic(stack2), intrinsic(stack_int)


if JIT_ENABLED:
    _s1, _s2, _si = _stack_intrinsics()
    scratch = cast(Callable[[int], np.ndarray], _s1)
    scratch2 = cast(Callable[[int, int], np.ndarray], _s2)
    scratch_int = cast(Callable[[int], np.ndarray], _si)
