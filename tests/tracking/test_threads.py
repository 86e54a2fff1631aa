"""The aligner holds BLAS to one thread only while it runs, and gives the caller's setting back."""

from __future__ import annotations

from threadpoolctl import ThreadpoolController

from vscli.tracking.zncc_ic import single_thread_blas


def _blas_threads() -> list[int]:
    libs = ThreadpoolController().select(user_api="blas").lib_controllers
    return [int(lib.get_num_threads()) for lib in libs]


def test_single_thread_blas_is_reentrant_and_restores_the_thread_count() -> None:
    before = _blas_threads()
    with single_thread_blas():
        assert all(n == 1 for n in _blas_threads())
        with single_thread_blas():
            assert all(n == 1 for n in _blas_threads())
        # leaving the inner context keeps the limit of the outer one
        assert all(n == 1 for n in _blas_threads())
    assert _blas_threads() == before
