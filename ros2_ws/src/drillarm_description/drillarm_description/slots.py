"""Named slot layouts of the float64 vectors that the numba kernels read.

A kernel takes its parameters as one float64 vector (few arguments, no Python objects in
nopython code). The meaning of each index is defined once, as an ordered tuple of
``(NAME, meaning)`` pairs per section, and :meth:`SlotLayout.define` turns it into an
``IntEnum`` (``PlantSlot.A1``, ``PitchModelSlot.A1``, ...): the kernels index with the members
(numba folds them to integer constants), the docstring lists the slots, and
:meth:`SlotLayout.pack` fills a vector by name, so the order of the slots cannot drift
between the code that writes a vector and the kernels that read it.

Each layout is defined in the module of the kernels that read it: numba's on-disk cache is
keyed by that module's source, so a changed layout recompiles them.
"""
from __future__ import annotations

from collections.abc import Sequence
from enum import IntEnum

import numpy as np

Section = tuple[int, Sequence[tuple[str, str]]]
"""(index of the first slot, ((NAME, meaning), ...)): consecutive slots of a layout."""


class SlotLayout(IntEnum):
    """Base of a layout: members are slot indices; build one with :meth:`define`."""

    @classmethod
    def define(cls, name: str, sections: Sequence[Section], *, size: int | None = None,
               module: str | None = None, summary: str = "") -> type[SlotLayout]:
        """The layout ``name`` with the slots of ``sections`` (vector length ``size``, default: last + 1).

        Names and indices must be unique (an ``IntEnum`` would silently alias equal values).
        """
        members: list[tuple[str, int]] = []
        lines: list[str] = []
        for start, fields in sections:
            for i, (slot, meaning) in enumerate(fields):
                members.append((slot, start + i))
                lines.append(f"- ``{slot}`` = {start + i}: {meaning}")
        names = [m[0] for m in members]
        idx = [m[1] for m in members]
        if len(set(names)) != len(names) or len(set(idx)) != len(idx) or min(idx) < 0:
            raise ValueError(f"{name}: slot names and indices must be unique and >= 0: {members}")
        n = max(idx) + 1 if size is None else int(size)
        if n <= max(idx):
            raise ValueError(f"{name}: size {n} does not hold slot {max(idx)}")
        layout = cls(name, members, module=module, qualname=name)
        layout.__doc__ = (summary + "\n\n" if summary else "") + f"Vector length {n}.\n\n" + "\n".join(lines)
        layout._vector_size = n
        return layout

    @classmethod
    def vector_size(cls) -> int:
        """Length of a vector with this layout (unused slots, if any, stay 0)."""
        return cls._vector_size

    @classmethod
    def pack(cls, **values: float) -> np.ndarray:
        """A new float64 vector with every slot of this layout set by name (all required, no others)."""
        missing = [m.name for m in cls if m.name not in values]
        extra = sorted(set(values) - set(cls.__members__))
        if missing or extra:
            raise ValueError(f"{cls.__name__}.pack: missing slots {missing}, unknown slots {extra}")
        out = np.zeros(cls.vector_size())
        for m in cls:
            out[m] = values[m.name]
        return out
