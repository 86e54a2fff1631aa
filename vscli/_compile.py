"""One source for the NumPy path and a compiled kernel: a plain-float function compiled by numba
as it is written (:func:`same_source`)."""

from __future__ import annotations

import types
from collections.abc import Callable, Sequence
from typing import Any

from numba import njit


def same_source(fn: Any, **calls: Any) -> Any:
    """``fn`` compiled (numba, ``cache=True``) from its own code, the functions it calls
    (``calls``, by name) replaced by their compiled versions; its other globals (constants,
    ``math``) are its module's.

    Compile each function once (numba keys its cache by the function's file and name). numba
    checks a cached kernel against the kernel's own file only: a kernel that calls ``fn`` keeps
    the old code after an edit of ``fn``'s file alone. Its loader must check it against the NumPy
    path and ``recompile`` it when they differ (:func:`agrees_or_recompiled`)."""
    namespace = dict(fn.__globals__, **calls)
    copy = types.FunctionType(fn.__code__, namespace, fn.__name__, fn.__defaults__, fn.__closure__)
    copy.__qualname__ = fn.__qualname__
    copy.__module__ = fn.__module__
    return njit(cache=True)(copy)


def agrees_or_recompiled(
    kernels: Sequence[Any], disagreement: Callable[[], float], tolerance: float
) -> float | None:
    """None when the ``kernels`` agree with the NumPy path (``disagreement()``, relative, at most
    ``tolerance``), compiled afresh first if they did not (``recompile``, in order, which also
    rewrites numba's cache: a cache older than a file it compiled in); else the disagreement that
    remains (NaN when not finite). The loaders of kernels built with :func:`same_source` call it."""
    if disagreement() <= tolerance:
        return None
    for kernel in kernels:
        kernel.recompile()
    worst = disagreement()
    return None if worst <= tolerance else worst
