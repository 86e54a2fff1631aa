"""SSD inverse-compositional homography alignment (Baker & Matthews 2004): the baseline that ZNCC
improves on under illumination change. Same engine as :mod:`vscli.tracking.zncc_ic` with the raw
intensity residual ``r = I(W(x; p)) − T(x)`` and ``J = ∇T ∂W/∂p``."""

from __future__ import annotations

from typing import Any

from numpy.typing import NDArray

from vscli.tracking.zncc_ic import FloatArray, TemplateAligner

__all__ = ["ssd_aligner"]


def ssd_aligner(target_gray: NDArray[Any], polygon_px: FloatArray, **options: Any) -> TemplateAligner:
    """A :class:`TemplateAligner` with the SSD residual (options as for TemplateAligner)."""
    return TemplateAligner(target_gray, polygon_px, residual="ssd", **options)
