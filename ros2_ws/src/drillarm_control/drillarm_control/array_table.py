"""Many numpy arrays handed to a compiled function as one table of addresses.

numba unboxes every array argument of a call from Python, ~70 ns each on this project's machines
(README, Benchmarks). The compiled controller period works on 36 arrays, which made ~3 us
of its call. An :class:`ArrayTable` records the address and shape of each of a fixed set of arrays
once; compiled code views them again with ``numba.carray`` (``view_*`` below), so a call passes
one int64 table instead of 36 arrays.

Safety rules, checked when the table is made:

* the table holds a reference to every array it points at, so none can be freed while the table
  exists (its owner keeps the table);
* every array must be C-contiguous and have exactly the dtype and number of dimensions its slot
  declares (:data:`F64_1` ...): the views assume both;
* every array must be writeable, except in a read-only slot (:data:`F64_1_RO`): its view is
  writeable too, so the compiled code must only read it.

The views alias the arrays: what compiled code writes through them, Python sees, as with passing
the arrays themselves.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import carray, njit, types
from numba.extending import intrinsic

F64_1, F64_2, F64_3 = (np.float64, 1), (np.float64, 2), (np.float64, 3)
I64_1, I32_1 = (np.int64, 1), (np.int32, 1)
F64_1_RO = (np.float64, 1, "read-only")
"""Slot kinds: (dtype, number of dimensions[, "read-only": the array may be read-only])."""

TABLE_COLUMNS = 4
"""Columns of a table row: address, then up to three dimensions (unused ones 1)."""


class ArrayTable:
    """The addresses and shapes of ``arrays`` (one row each), with ``kinds`` [(dtype, ndim)] checked."""

    def __init__(self, arrays: Sequence[np.ndarray], kinds: Sequence[tuple]):
        if len(arrays) != len(kinds):
            raise ValueError(f"{len(arrays)} arrays for {len(kinds)} slots")
        rows = np.ones((len(arrays), TABLE_COLUMNS), dtype=np.int64)
        for i, (a, kind) in enumerate(zip(arrays, kinds, strict=True)):
            dtype, ndim = kind[0], kind[1]
            if not isinstance(a, np.ndarray) or a.dtype != dtype or a.ndim != ndim:
                raise TypeError(f"slot {i}: expected a {ndim}-D {np.dtype(dtype).name} array, got "
                                f"{getattr(a, 'ndim', '?')}-D {getattr(a, 'dtype', type(a).__name__)}")
            if not a.flags.c_contiguous:
                raise ValueError(f"slot {i}: the array is not C-contiguous")
            if not a.flags.writeable and kind[2:] != ("read-only",):
                raise ValueError(f"slot {i}: the array is read-only, and the compiled code writes it")
            rows[i, 0] = a.ctypes.data
            rows[i, 1:1 + ndim] = a.shape
        self.table = rows
        """int64 (len(arrays), TABLE_COLUMNS): address, dimensions."""
        self._keep = tuple(arrays)      # the arrays live as long as the table


def _pointer_intrinsic(nbtype):
    @intrinsic
    def as_pointer(typingctx, addr):
        if not isinstance(addr, types.Integer):
            return None
        sig = types.CPointer(nbtype)(addr)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(signature.return_type))
        return sig, codegen
    return as_pointer


_f64_ptr = _pointer_intrinsic(types.float64)
_i64_ptr = _pointer_intrinsic(types.int64)
_i32_ptr = _pointer_intrinsic(types.int32)


@njit(cache=True)
def view_f64_1(tab, i):
    """Row ``i`` of an :class:`ArrayTable` as a 1-D float64 array (no copy)."""
    return carray(_f64_ptr(tab[i, 0]), (tab[i, 1],))


@njit(cache=True)
def view_f64_2(tab, i):
    return carray(_f64_ptr(tab[i, 0]), (tab[i, 1], tab[i, 2]))


@njit(cache=True)
def view_f64_3(tab, i):
    return carray(_f64_ptr(tab[i, 0]), (tab[i, 1], tab[i, 2], tab[i, 3]))


@njit(cache=True)
def view_i64_1(tab, i):
    return carray(_i64_ptr(tab[i, 0]), (tab[i, 1],))


@njit(cache=True)
def view_i32_1(tab, i):
    return carray(_i32_ptr(tab[i, 0]), (tab[i, 1],))
