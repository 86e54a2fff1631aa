"""compressedDepth images (compressed_depth_image_transport): 16UC1 PNGs hold millimetres, 32FC1
PNGs hold quantised inverse depth ``q = A / z + B`` with ``A, B`` in the 12-byte config header."""

from __future__ import annotations

import struct
from types import SimpleNamespace

import cv2
import numpy as np

from vscli.recordings.bags import COMPRESSED, decode_depth


def _message(fmt: str, header: bytes, png: np.ndarray) -> SimpleNamespace:
    ok, buf = cv2.imencode(".png", png)
    assert ok
    return SimpleNamespace(format=fmt, data=header + buf.tobytes())


def test_32fc1_compressed_depth_is_decoded_from_its_inverse_depth_quantisation() -> None:
    # the transport's defaults: depth_quantization A = 100, depth_max = 10 m, B = 1 - A / depth_max
    quant_a, depth_max = 100.0, 10.0
    quant_b = 1.0 - quant_a / depth_max
    depth = np.array([[0.5, 0.8, 1.25], [2.0, np.nan, 4.0]], dtype=np.float32)
    inv = np.zeros(depth.shape, np.uint16)
    good = np.isfinite(depth)
    inv[good] = np.round(quant_a / depth[good] + quant_b).astype(np.uint16)
    header = struct.pack("<iff", 0, quant_a, quant_b)  # ConfigHeader: format (PNG = 0), depthParam[2]
    msg = _message("32FC1; compressedDepth png", header, inv)
    out = decode_depth(msg, COMPRESSED, "/camera/depth/image_raw/compressedDepth")
    expected = np.where(good, quant_a / (inv.astype(np.float64) - quant_b), np.nan)
    np.testing.assert_allclose(out, expected, rtol=1e-6, equal_nan=True)
    # the quantisation is fine at short range: within 3 mm of the true depth below 1.3 m
    near = good & (depth < 1.3)
    assert np.abs(out[near] - depth[near]).max() < 3e-3


def test_16uc1_compressed_depth_is_millimetres() -> None:
    mm = np.array([[500, 0, 1250], [2000, 65535, 4000]], dtype=np.uint16)
    header = struct.pack("<iff", 0, 0.0, 0.0)
    msg = _message("16UC1; compressedDepth png", header, mm)
    out = decode_depth(msg, COMPRESSED, "/camera/depth/image_raw/compressedDepth")
    expected = np.where(mm > 0, mm * 1e-3, np.nan)
    np.testing.assert_allclose(out, expected, rtol=1e-6, equal_nan=True)
