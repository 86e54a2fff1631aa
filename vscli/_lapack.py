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

__all__ = ["dposv", "dpotrf", "dpotrs", "dtrtrs", "flapack_loaded_alone"]

_NAME = "scipy.linalg._flapack"
_ROUTINES = ("dposv", "dpotrf", "dpotrs", "dtrtrs")


def _load_alone() -> ModuleType | None:
    """``scipy.linalg._flapack`` without ``scipy.linalg`` (None when it cannot be loaded so)."""
    if _NAME in sys.modules:
        return sys.modules[_NAME]
    import scipy  # ~10 ms: SciPy's own start-up (on Windows, the folders of its DLLs)

    folder = Path(scipy.__path__[0]) / "linalg"
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = folder / f"_flapack{suffix}"
        if path.is_file():
            break
    else:
        return None
    loader = importlib.machinery.ExtensionFileLoader(_NAME, str(path))
    spec = importlib.util.spec_from_file_location(_NAME, path, loader=loader)
    if spec is None:
        return None
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    sys.modules[_NAME] = module
    return module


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
