"""Numba compilations of one kernel source: a serial and a parallel one that do not share a cache entry.

Numba's on-disk cache (``cache=True``) keys a compiled function by its qualified name, source line, signature and
bytecode — not by ``parallel=``. Two dispatchers made from the same Python function (a ``prange`` kernel compiled
once with ``parallel=True`` and once without, as a serial reference or for small arrays) would therefore
overwrite each other's cache entry, and the next process would load the serial code for the parallel dispatcher or
the reverse. :func:`twins` gives the parallel compilation a copy of the function under its own name
(``<name>_parallel``), hence its own cache files; the two compute the same bits (the kernels are race-free).
"""
from __future__ import annotations

import types

import numba

__all__ = ["twins"]


def _renamed(fn, suffix: str):
    g = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + suffix, fn.__defaults__, fn.__closure__)
    g.__qualname__ = fn.__qualname__ + suffix
    g.__module__, g.__doc__ = fn.__module__, fn.__doc__
    return g


def twins(fn, **jit_options):
    """(serial, parallel) Numba dispatchers of ``fn`` (``prange`` runs as ``range`` in the serial one), each with
    its own cache entry; ``jit_options`` (e.g. ``cache=True, nogil=True``) apply to both."""
    serial = numba.njit(**jit_options)(fn)
    parallel = numba.njit(parallel=True, **jit_options)(_renamed(fn, "_parallel"))
    return serial, parallel
