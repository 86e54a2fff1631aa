"""``vscli._lapack``: SciPy's LAPACK wrappers without importing scipy.linalg (docs/performance.md,
Round 6), the very functions ``scipy.linalg.lapack`` gives, and the fallback to it."""

from __future__ import annotations

from tests.fresh_imports import loaded_after

ROUTINES = ["dposv", "dpotrf", "dpotrs", "dtrtrs"]


def test_the_routines_load_without_scipy_linalg_and_are_scipys() -> None:
    code = (
        "import vscli._lapack as ours\n"
        "assert ours.flapack_loaded_alone()\n"
        "assert 'scipy.linalg' not in sys.modules, 'scipy.linalg imported'\n"
        "import scipy.linalg.lapack as public\n"  # a later import of scipy.linalg reuses the module
        f"assert all(getattr(ours, n) is getattr(public, n) for n in {ROUTINES!r})\n"
        "import scipy.linalg\n"
        "assert scipy.linalg.cholesky([[4.0, 2.0], [2.0, 3.0]])[0, 1] == 1.0\n"
    )
    assert loaded_after(code, ["scipy.linalg"]) == ["scipy.linalg"]


def test_without_the_extension_file_the_public_module_serves() -> None:
    code = (
        "import importlib.machinery\n"
        "importlib.machinery.EXTENSION_SUFFIXES[:] = []\n"  # no file of that name is found
        "import vscli._lapack as ours\n"
        "import scipy.linalg.lapack as public\n"
        "assert not ours.flapack_loaded_alone()\n"
        f"assert all(getattr(ours, n) is getattr(public, n) for n in {ROUTINES!r})\n"
    )
    assert loaded_after(code, ["scipy.linalg"]) == ["scipy.linalg"]


def test_numba_loads_the_kernels_without_scipy_linalg() -> None:
    """numba's BLAS check and LAPACK pointers (``scipy.linalg.cython_blas``, ``cython_lapack``) are
    the modules registered on their own by ``cython_tables_for_numba``; the plane fit's kernel
    calls LAPACK (``np.linalg.eigh``), the joint loop's none."""
    code = (
        "from vscli.tracking.features import load_plane_kernel\n"
        "assert load_plane_kernel() is None, load_plane_kernel()\n"
        "assert 'scipy.linalg' not in sys.modules, 'scipy.linalg imported'\n"
        "import scipy.linalg\n"
        "from scipy.linalg import cython_blas, cython_lapack\n"
        "assert cython_blas is sys.modules['scipy.linalg.cython_blas']\n"
        "assert 'dgemm' in cython_blas.__pyx_capi__ and 'dsyevd' in cython_lapack.__pyx_capi__\n"
    )
    assert loaded_after(code, ["numba", "scipy.linalg"]) == ["numba", "scipy.linalg"]
