"""e_AL = sqrt(1/M Σ ‖H c_i − H* c_i‖²) over the M template vertices (POT-210's 1/4 for a quad)."""

from __future__ import annotations

import numpy as np

from vscli.tracking.metrics import alignment_errors

QUAD = np.array([[10.0, 20.0], [110.0, 20.0], [110.0, 90.0], [10.0, 90.0]])


def _translation(du: float, dv: float) -> np.ndarray:
    return np.array([[1.0, 0.0, du], [0.0, 1.0, dv], [0.0, 0.0, 1.0]])


def test_a_pure_shift_gives_its_length_and_scale_of_h_does_not_matter() -> None:
    truth = np.array([[1.1, 0.05, 30.0], [-0.02, 0.95, 12.0], [1e-4, -2e-4, 1.0]])
    est = _translation(3.0, 4.0) @ truth
    e = alignment_errors(np.stack([est, 7.0 * est]), np.stack([truth, truth]), QUAD)
    np.testing.assert_allclose(e, [5.0, 5.0], rtol=1e-12)


def test_the_mean_is_over_the_polygon_vertices() -> None:
    truth = np.eye(3)
    centre = QUAD.mean(axis=0)
    # a scaling about the quad's centre moves every corner by (k - 1) |c_i - centre|
    k = 1.02
    scale = _translation(*centre) @ np.diag([k, k, 1.0]) @ _translation(*-centre)
    radius = np.linalg.norm(QUAD - centre, axis=1)
    expected = (k - 1.0) * np.sqrt(np.mean(radius**2))
    np.testing.assert_allclose(alignment_errors(scale[None], truth[None], QUAD), [expected], rtol=1e-10)
    # a triangle template: the mean over its 3 vertices, not over 4 corners
    triangle = QUAD[:3]
    shift = _translation(1.0, 0.0)
    np.testing.assert_allclose(alignment_errors(shift[None], truth[None], triangle), [1.0], rtol=1e-12)


def test_a_lost_frame_is_nan() -> None:
    e = alignment_errors(np.full((1, 3, 3), np.nan), np.eye(3)[None], QUAD)
    assert np.isnan(e[0])
