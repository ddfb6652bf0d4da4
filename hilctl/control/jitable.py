"""One source for the controller math: ``@jitable`` marks what the compiled core compiles as is.

A marked function stays the plain Python function the reference controllers call; importing the
compiled core (``hilctl.control.compiled``) registers every marked function with numba
(``numba.extending.register_jitable``), so its kernels compile the very same source. The reference
path never imports numba, and there is no second copy of the math to keep equal.

A jitable function keeps to what CPython and numba run alike, operation for operation: float
scalars and tuples, and sequences indexed by int (a list or tuple in the reference, an array row
or slice in a kernel). Constants come as one such sequence unpacked at the top (``EsoConstants``,
``TwoLinkModel.coefficients``): a tuple for the reference, a slice of the kernel's constant array.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, MutableSequence, Sequence
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

F = TypeVar("F", bound=Callable[..., Any])

#: floats read by index: a list or tuple in the reference, an array row or slice in a kernel
Floats = Sequence[float] | NDArray[np.float64]
#: floats written by index, likewise
MutFloats = MutableSequence[float] | NDArray[np.float64]

#: every marked function, in the order of definition (the compiled core registers them all)
JITABLE: list[Callable[..., Any]] = []


def jitable(fn: F) -> F:
    """Mark ``fn`` as controller math the compiled core compiles; returns it unchanged."""
    JITABLE.append(fn)
    return fn


def offsets(*sizes: int, start: int = 0) -> tuple[int, ...]:
    """The first slot of each of consecutive blocks of ``sizes`` slots, then the end.

    A layout is written as names and sizes, ``X, Y, END = offsets(2, 5)``: a block grows or a
    new one goes in without renumbering the rest (numba reads such module ints as constants).
    """
    return tuple(itertools.accumulate(sizes, initial=start))
