"""numba, imported without the optional libraries it probes for and these kernels never use.

At import (or at its first compile or cache load) numba probes: ``numba.np.arraymath`` imports
scipy.linalg (0.25-0.8 s of a run's start-up, most of it scipy's array-API shim touching numpy.f2py,
numpy.ma and numpy.testing) only to pick a BLAS inner product for ``np.correlate``/``np.convolve``;
``numba.core.typing.cffi_utils`` imports cffi and pycparser (about 0.08 s) to type cffi calls. The
kernels call neither, so those modules are loaded with the dependency hidden; the block is lifted
right after, and ``np.dot``/``np.linalg`` in a kernel would still import scipy when typed. A module
of its own: numba invalidates a kernel's cache when the kernel's file changes, not this one.
"""

from __future__ import annotations

import sys
from types import ModuleType

#: numba module -> the optional dependency it probes for (hidden while it is imported)
PROBES = {"numba.np.arraymath": "scipy.linalg.cython_blas", "numba.core.typing.cffi_utils": "cffi"}


def _loaded(name: str) -> bool:
    """``name`` or its parent package is imported already (hiding it would only cost features)."""
    return name in sys.modules or name.rpartition(".")[0] in sys.modules


def import_numba() -> ModuleType:
    """``numba``, its probing modules loaded with their optional dependencies hidden."""
    hidden = [dep for mod, dep in PROBES.items() if mod not in sys.modules and not _loaded(dep)]
    for dep in hidden:
        sys.modules[dep] = None  # type: ignore[assignment]  # None makes an import raise ImportError
    try:
        for mod in PROBES:
            __import__(mod)
    finally:
        for dep in hidden:
            del sys.modules[dep]
    import numba

    return numba
