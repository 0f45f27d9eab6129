"""Which wrench components an allocation mode assigns, and in which order it gives them up.

A body wrench is ``[fx, fy, fz, tx, ty, tz]`` in FRD (N, N m). FA-CCAP (eq. 10)
assigns all six components; VT-CCAP (eq. 11) assigns ``fz`` (minus the collective
thrust) and the three torques, leaving ``fx, fy`` free.

When the target is not attainable, the allocator meets the levels in order, each as
well as it can without giving up anything a previous level achieved (a lexicographic,
or "prioritised", least-squares problem). Inside one level the error is shared by a
weighted least-squares fit with the per-component ``wrench_weights`` (QCAT's ``Wv``).
Defaults, most important first: torques (attitude is what keeps the vehicle flying),
then lateral force, then thrust.

>>> levels_for('fa')
((3, 4, 5), (0, 1), (2,))
>>> levels_for('vt', [['fz', 'tz'], ['tx', 'ty']])
((2, 5), (3, 4))
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import StrEnum
from numbers import Integral

from modular_vtol_model.errors import ModelError

#: Names of the six components of a body wrench, in array order.
COMPONENT_NAMES = ('fx', 'fy', 'fz', 'tx', 'ty', 'tz')


class AllocationMode(StrEnum):
    """The two constrained allocation problems of Section III."""

    #: FA-CCAP, eq. (10): the full 6-D wrench.
    FA = 'fa'
    #: VT-CCAP, eq. (11): thrust along body z and the three torques.
    VT = 'vt'


#: Wrench components (indices into ``[fx, fy, fz, tx, ty, tz]``) assigned by each mode.
ALLOCATED_COMPONENTS: dict[AllocationMode, tuple[int, ...]] = {
    AllocationMode.FA: (0, 1, 2, 3, 4, 5),
    AllocationMode.VT: (2, 3, 4, 5),
}

#: Default priority levels, most important first.
DEFAULT_LEVELS: dict[AllocationMode, tuple[tuple[str, ...], ...]] = {
    AllocationMode.FA: (('tx', 'ty', 'tz'), ('fx', 'fy'), ('fz',)),
    AllocationMode.VT: (('tx', 'ty', 'tz'), ('fz',)),
}


def parse_mode(mode: str | AllocationMode) -> AllocationMode:
    """``'fa'``/``'vt'`` (any case) -> :class:`AllocationMode`; raises ModelError otherwise."""
    try:
        return AllocationMode(str(mode).lower())
    except ValueError:
        raise ModelError(f"allocation mode must be 'fa' or 'vt', got {mode!r}") from None


def levels_for(
    mode: str | AllocationMode, levels: Sequence[Sequence[str | int]] | None = None
) -> tuple[tuple[int, ...], ...]:
    """Validated priority levels as component indices, most important first.

    Args:
        mode: the allocation mode.
        levels: groups of component names (``'fx'`` ... ``'tz'``) or indices (0-5);
            None for :data:`DEFAULT_LEVELS`. Together they must name every component
            the mode assigns exactly once. One group holding all of them gives a plain
            weighted least-squares fit (QCAT's single-level ``Wv``).

    Raises:
        ModelError: unknown name, a component twice, missing or not assigned by the mode.
    """
    m = parse_mode(mode)
    groups = DEFAULT_LEVELS[m] if levels is None else levels
    allocated = ALLOCATED_COMPONENTS[m]
    result: list[tuple[int, ...]] = []
    seen: set[int] = set()
    for group in groups:
        indices = tuple(_component_index(c) for c in group)
        if not indices:
            raise ModelError('a priority level must name at least one wrench component')
        for index in indices:
            if index not in allocated:
                raise ModelError(f"mode '{m}' does not assign {COMPONENT_NAMES[index]}")
            if index in seen:
                raise ModelError(f'{COMPONENT_NAMES[index]} appears in two priority levels')
            seen.add(index)
        result.append(indices)
    missing = [COMPONENT_NAMES[i] for i in allocated if i not in seen]
    if missing:
        raise ModelError(f"priority levels miss {', '.join(missing)} (mode '{m}' assigns them)")
    return tuple(result)


def _component_index(component: str | int) -> int:
    if isinstance(component, str):
        try:
            return COMPONENT_NAMES.index(component.lower())
        except ValueError:
            raise ModelError(f'unknown wrench component {component!r} (known: {", ".join(COMPONENT_NAMES)})') from None
    if isinstance(component, bool) or not isinstance(component, Integral) or not 0 <= component < len(COMPONENT_NAMES):
        raise ModelError(f'wrench component index must be 0-5, got {component!r}')
    return int(component)
