"""One source for numpy code and numba-compiled code.

A function marked :func:`jitable` stays plain Python: called with numpy arrays
every operation is a ufunc, so one call serves every valve.  Called from a
numba kernel it is compiled for scalars.  So each equation is written once and
has both faces.  The few element-wise choices (``if`` on a value) go through
:func:`where`, which is ``np.where`` in numpy code and a plain branch when
compiled.  Without numba (it is in requirements/base.in, but optional) the
decorators leave the functions as they are: the numpy face is unchanged and the
scalar face runs as ordinary Python.

:data:`FINGERPRINT` hashes this package's source.  numba's on-disk cache only
notices edits to the file that defines a cached kernel, not to the functions
it calls; a cached kernel elsewhere (ctamd_sim) keeps the fingerprint in its
closure, which numba does hash, so editing the physics here recompiles it.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

try:
    import numba
    from numba.extending import overload, register_jitable
except ImportError:   # optional: everything still runs, uncompiled
    numba = None

FINGERPRINT = int(hashlib.sha256(b''.join(
    f.read_bytes() for f in sorted(Path(__file__).parent.glob('*.py')))).hexdigest()[:15], 16)


def available() -> bool:
    """True when numba is installed (compiled kernels exist)."""
    return numba is not None


def njit(*args, **kw):
    """numba.njit, or the function itself without numba."""
    if numba is not None:
        return numba.njit(*args, **kw)
    if args and callable(args[0]):
        return args[0]
    return lambda fn: fn


def jitable(fn=None, *, inline=False):
    """Plain Python for numpy arrays; compiled when a numba kernel calls it.

    inline=True inlines it at numba's IR level (for a large function LLVM would leave as a
    call); such a function must not branch on ``x is None`` of its own arguments, because
    after inlining numba no longer prunes those branches."""
    if fn is None:
        return lambda f: jitable(f, inline=inline)
    if numba is None:
        return fn
    return register_jitable(inline='always' if inline else 'never')(fn)


def vectorize(signature):
    """A ufunc from a scalar function: compiled with numba, np.vectorize without."""
    def wrap(fn):
        if numba is None:
            return np.vectorize(fn, otypes=[float])
        return numba.vectorize([signature], cache=True)(fn)
    return wrap


def where(cond, a, b):
    """np.where in numpy code; ``a if cond else b`` when compiled."""
    return np.where(cond, a, b)


if numba is not None:
    @overload(where, inline='always')
    def _where_scalar(cond, a, b):
        def impl(cond, a, b):
            return a if cond else b
        return impl


def cummin(a):
    """The running minimum of a 1-D array: np.minimum.accumulate in numpy code, a loop when
    compiled (numba has no ufunc accumulate)."""
    return np.minimum.accumulate(a)


if numba is not None:
    @overload(cummin, inline='always')
    def _cummin_compiled(a):
        def impl(a):
            out = np.empty(a.shape[0])
            m = np.inf
            for i in range(a.shape[0]):
                if a[i] < m:
                    m = a[i]
                out[i] = m
            return out
        return impl
