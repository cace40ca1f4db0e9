"""array_table: arrays handed to compiled code as one table of addresses (pure, no ROS).

The views must alias the arrays (what compiled code writes, Python sees), and a table must refuse
an array its slot cannot view safely: a wrong dtype or rank, a strided view, a read-only array in a
writeable slot."""
from __future__ import annotations

import numpy as np
import pytest
from drillarm_control import array_table as AT
from numba import njit


@njit(cache=False)
def _touch(tab):
    a = AT.view_f64_1(tab, 0)
    b = AT.view_f64_2(tab, 1)
    c = AT.view_f64_3(tab, 2)
    d = AT.view_i64_1(tab, 3)
    e = AT.view_i32_1(tab, 4)
    a[a.size - 1] = 1.5
    b[b.shape[0] - 1, b.shape[1] - 1] = 2.5
    c[1, 2, 3] = 3.5
    d[0] += 7
    e[e.size - 1] = -4
    return a.size + b.size + c.size + d.size + e.size


def test_views_alias_the_arrays_with_their_shapes():
    arrays = [np.zeros(5), np.zeros((3, 4)), np.zeros((2, 3, 4)), np.arange(3, dtype=np.int64),
              np.zeros(6, dtype=np.int32)]
    t = AT.ArrayTable(arrays, (AT.F64_1, AT.F64_2, AT.F64_3, AT.I64_1, AT.I32_1))
    assert _touch(t.table) == sum(a.size for a in arrays)
    assert arrays[0][4] == 1.5 and arrays[1][2, 3] == 2.5 and arrays[2][1, 2, 3] == 3.5
    assert arrays[3][0] == 7 and arrays[4][5] == -4
    assert np.count_nonzero(arrays[0]) == 1 and np.count_nonzero(arrays[1]) == 1   # nothing else written


_REFUSED = {
    "float32 in a float64 slot": (lambda: np.zeros(4, dtype=np.float32), AT.F64_1, "float64"),
    "2-D in a 1-D slot": (lambda: np.zeros((2, 2)), AT.F64_1, "1-D"),
    "int32 in an int64 slot": (lambda: np.zeros(4, dtype=np.int32), AT.I64_1, "int64"),
    "a strided view": (lambda: np.zeros(8)[::2], AT.F64_1, "C-contiguous"),
    "a transposed matrix": (lambda: np.zeros((4, 4)).T, AT.F64_2, "C-contiguous"),
    "a list": (lambda: [0.0, 1.0], AT.F64_1, "array"),
}


@pytest.mark.parametrize("case", sorted(_REFUSED))
def test_a_slot_refuses_what_it_cannot_view(case):
    make, kind, why = _REFUSED[case]
    with pytest.raises((TypeError, ValueError), match=why):
        AT.ArrayTable([make()], (kind,))


def test_read_only_arrays_only_in_read_only_slots():
    ro = np.zeros(3)
    ro.flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):
        AT.ArrayTable([ro], (AT.F64_1,))
    assert AT.ArrayTable([ro], (AT.F64_1_RO,)).table[0, 1] == 3


def test_the_table_keeps_its_arrays_alive():
    import gc
    import weakref

    class Owned(np.ndarray):
        pass
    a = np.zeros(4).view(Owned)
    gone = weakref.ref(a)
    t = AT.ArrayTable([a], (AT.F64_1,))
    del a
    gc.collect()
    assert gone() is not None and t.table[0, 0] == gone().ctypes.data


def test_counts_must_match():
    with pytest.raises(ValueError, match="2 arrays for 1 slots"):
        AT.ArrayTable([np.zeros(1), np.zeros(1)], (AT.F64_1,))
