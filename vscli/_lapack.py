"""The LAPACK routines the EKF and the robot's kinematics call every period (``dpotrf``,
``dpotrs``, ``dtrtrs``, ``dposv``): SciPy's own f2py wrappers, without importing ``scipy.linalg``.

``scipy.linalg.lapack.dpotrf`` and the others *are* the functions of the extension module
``scipy.linalg._flapack`` (``from scipy.linalg._flapack import *``); importing them the usual way
runs ``scipy/linalg/__init__.py`` first, which loads all of scipy.linalg and, through
``scipy._lib._array_api``, array_api_compat, ``numpy.f2py`` and more: 0.2-0.3 s of every
``vscli simulate`` and ``vscli estimate`` start-up (docs/performance.md, Round 6), for four
functions. This module loads that one extension module from SciPy's installed files under its
own name (registered in ``sys.modules``, so a later ``import scipy.linalg`` finds and reuses it):
the same compiled routines, the same results to the bit. Where that is not possible (another
SciPy layout, a platform where the extension cannot load on its own) it falls back to the
public ``scipy.linalg.lapack``, the same functions at the usual cost.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = ["cython_tables_for_numba", "dposv", "dpotrf", "dpotrs", "dtrtrs", "flapack_loaded_alone"]

_ROUTINES = ("dposv", "dpotrf", "dpotrs", "dtrtrs")


def _load_alone(stem: str = "_flapack") -> ModuleType | None:
    """The extension module ``scipy.linalg.<stem>`` without ``scipy.linalg`` (None when it cannot
    be loaded so)."""
    name = f"scipy.linalg.{stem}"
    if name in sys.modules:
        return sys.modules[name]
    if "scipy.linalg" in sys.modules:  # the package is loaded: its usual import costs nothing more
        return importlib.import_module(name)
    import scipy  # ~10 ms: SciPy's own start-up (on Windows, the folders of its DLLs)

    folder = Path(scipy.__path__[0]) / "linalg"
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = folder / f"{stem}{suffix}"
        if path.is_file():
            break
    else:
        return None
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    if spec is None:
        return None
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    sys.modules[name] = module
    return module


def cython_tables_for_numba() -> bool:
    """Register ``scipy.linalg.cython_blas`` and ``scipy.linalg.cython_lapack`` loaded on their own,
    before numba loads a kernel. numba checks for BLAS when it loads its first compiled function
    (``numba.np.linalg.ensure_blas``, ``import scipy.linalg.cython_blas``) and takes LAPACK's
    function pointers from ``cython_lapack``; importing them the usual way loads all of
    ``scipy.linalg`` (0.1-0.3 s, as above). An import of a registered submodule finds it in
    ``sys.modules`` and does not load the package. Returns whether both are registered (False:
    numba imports them the usual way). One difference remains: after a later ``import scipy.linalg``
    the attribute ``scipy.linalg.cython_blas`` is missing (``from scipy.linalg import
    cython_blas`` and ``importlib.import_module`` find the module)."""
    try:
        return all(_load_alone(stem) is not None for stem in ("cython_blas", "cython_lapack"))
    except Exception:  # any failure: numba's own import is the fallback
        return False


def _routines() -> tuple[dict[str, Any], bool]:
    try:
        module = _load_alone()
    except Exception:  # any failure: the public import below is the fallback
        module = None
    if module is not None and all(callable(getattr(module, name, None)) for name in _ROUTINES):
        return {name: getattr(module, name) for name in _ROUTINES}, True
    from scipy.linalg import lapack

    return {name: getattr(lapack, name) for name in _ROUTINES}, False


_FOUND, _ALONE = _routines()

dposv = _FOUND["dposv"]
dpotrf = _FOUND["dpotrf"]
dpotrs = _FOUND["dpotrs"]
dtrtrs = _FOUND["dtrtrs"]


def flapack_loaded_alone() -> bool:
    """Whether the routines came from ``scipy.linalg._flapack`` loaded without ``scipy.linalg``
    (False: from the public ``scipy.linalg.lapack``, the fallback)."""
    return _ALONE
