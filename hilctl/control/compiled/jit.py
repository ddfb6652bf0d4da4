"""numba for the controller math: compile the ``@jitable`` functions and cache kernels soundly.

``kernel`` is ``njit(cache=True)`` with one addition: numba keys a cached kernel on its own file
only, while the kernels call the ``@jitable`` math of the controllers' modules. The cache key
here also holds a hash of those modules' sources, so editing any of them recompiles its callers
instead of loading a stale kernel. Without a writable cache location (NUMBA_CACHE_DIR, the
package's ``__pycache__``, the user's cache) numba refuses caching: kernels compile per process.
"""

from __future__ import annotations

import hashlib
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from hilctl.control.compiled.lean_numba import import_numba
from hilctl.control.jitable import JITABLE

numba = import_numba()
from numba.core.caching import FunctionCache  # noqa: E402  (after import_numba's probes)
from numba.extending import register_jitable  # noqa: E402
from numba.np.unsafe.ndarray import to_fixed_tuple as _to_fixed_tuple  # noqa: E402

__all__ = ["inline", "kernel", "register_jitables", "to_fixed_tuple"]

F = TypeVar("F", bound=Callable[..., Any])

#: a 1-D array's first ``length`` (a constant) elements as a tuple, inside a kernel: the form in which
#: the jitable math takes its constants (unpacking a tuple costs nothing, an array a length check)
to_fixed_tuple = cast(Callable[[NDArray[np.float64], int], tuple[float, ...]], _to_fixed_tuple)

_REGISTERED: set[Callable[..., Any]] = set()
_HASH: dict[int, str] = {}  # number of jitable functions -> their sources' hash


def register_jitables() -> str:
    """Make every ``@jitable`` function defined so far callable from kernels; returns the hash of
    their modules' sources (part of each kernel's cache key)."""
    for fn in JITABLE:
        if fn not in _REGISTERED:
            # inlined where called: faster per cycle than calls passing array structs, and a
            # shorter first compile than one compiled function per piece and signature
            register_jitable(inline="always")(fn)
            _REGISTERED.add(fn)
    if len(JITABLE) not in _HASH:
        # this file too: how the functions are compiled (inlining) is decided here
        files = sorted({sys.modules[fn.__module__].__file__ or "" for fn in JITABLE} | {__file__})
        _HASH[len(JITABLE)] = hashlib.sha256(b"".join(Path(f).read_bytes() for f in files if f)).hexdigest()
    return _HASH[len(JITABLE)]


class _MathKeyedCache(FunctionCache):
    """numba's function cache, its index key extended by the hash of the ``@jitable`` sources."""

    def __init__(self, py_func: Callable[..., Any], math_hash: str) -> None:
        super().__init__(py_func)  # type: ignore[no-untyped-call]
        self.math_hash = math_hash

    def _index_key(self, sig: Any, codegen: Any) -> Any:
        return (*super()._index_key(sig, codegen), self.math_hash)  # type: ignore[no-untyped-call]


def inline(fn: F) -> F:
    """A kernel-only helper (it may use numba intrinsics), inlined where a kernel calls it."""
    register_jitable(inline="always")(fn)
    return fn


def kernel(fn: F) -> F:
    """``fn`` compiled in nopython mode, cached per the ``@jitable`` sources it may call."""
    math_hash = register_jitables()
    dispatcher = numba.njit(fn)
    try:
        dispatcher._cache = _MathKeyedCache(fn, math_hash)
    except RuntimeError as exc:
        warnings.warn(f"numba cache unavailable ({exc}); kernels compile in every process", stacklevel=2)
    return cast(F, dispatcher)
