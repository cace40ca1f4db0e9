"""Named slot layouts of the kernels' vectors and the one QP layout (issue 15, Kernels)."""
from __future__ import annotations

import numpy as np
import pytest
from drillarm_control import kernels as CK
from drillarm_control.ltv_mpc import QPLayout, QPSettingSlot
from drillarm_description.slots import SlotLayout
from drillarm_plant import _kernels as PK

LAYOUTS = (PK.PlantSlot, PK.PlantStateSlot, CK.SlewModelSlot, CK.PitchModelSlot, CK.ModelSlot, QPSettingSlot)


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda lay: lay.__name__)
def test_pack_fills_every_slot_by_name(layout):
    values = {m.name: float(i + 1) for i, m in enumerate(layout)}
    v = layout.pack(**values)
    assert v.shape == (layout.vector_size(),) and v.dtype == np.float64
    for m in layout:
        assert v[m] == values[m.name]
    assert np.count_nonzero(v) == len(layout)          # unnamed slots stay 0
    with pytest.raises(ValueError, match="missing"):
        layout.pack(**{k: x for k, x in list(values.items())[1:]})
    with pytest.raises(ValueError, match="unknown"):
        layout.pack(**values, NOT_A_SLOT=1.0)


def test_define_refuses_duplicate_names_and_indices():
    with pytest.raises(ValueError):
        SlotLayout.define("Dup", [(0, (("A", ""), ("A", "")))])
    with pytest.raises(ValueError):
        SlotLayout.define("Overlap", [(0, (("A", ""), ("B", ""))), (1, (("C", ""),))])
    with pytest.raises(ValueError):
        SlotLayout.define("Short", [(0, (("A", ""), ("B", "")))], size=1)


def test_model_layouts_share_the_common_slots():
    for m in CK.ModelSlot:
        assert CK.SlewModelSlot[m.name] == m == CK.PitchModelSlot[m.name]
    assert CK.SlewModelSlot.vector_size() == CK.PitchModelSlot.vector_size() == CK.PV_SIZE


@pytest.mark.parametrize("np_, nc", [(1, 1), (10, 3), (12, 12), (30, 5)])
def test_qp_layout_is_consistent(np_, nc):
    lay = QPLayout(np_, nc)
    rows = [lay.rows[k] for k in ("du", "u", "y_upper", "y_lower", "slack")]
    assert [r.start for r in rows[1:]] == [r.stop for r in rows[:-1]] and rows[0].start == 0
    assert rows[-1].stop == lay.m and lay.n == nc + 1
    w = [lay.work[k] for k in ("px", "q", "ax", "l", "u", "yfree", "srsp")]
    assert [s.start for s in w[1:]] == [s.stop for s in w[:-1]] and w[-1].stop == lay.size
    sizes = [s.stop - s.start for s in w]
    assert sizes == [lay.n_px, lay.n, lay.n_ax, lay.m, lay.m, np_, np_]
    p_rows, p_ptr, a_rows, a_ptr = lay.pattern
    assert p_ptr[-1] == p_rows.size == lay.n_px and a_ptr[-1] == a_rows.size == lay.n_ax
    assert np.all(np.diff(p_ptr) > 0) and np.all(np.diff(a_ptr) > 0)
    for c in range(lay.n):                             # upper triangle, rows sorted in each column
        pr = p_rows[p_ptr[c]:p_ptr[c + 1]]
        ar = a_rows[a_ptr[c]:a_ptr[c + 1]]
        assert np.all(pr <= c) and np.all(np.diff(pr) > 0) and np.all(np.diff(ar) > 0)
        assert ar.min() >= 0 and ar.max() < lay.m
