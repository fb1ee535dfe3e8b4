"""JPEG in and out of RGB images: the one encoder that camera backends, the recorder and datasets
share (OpenCV works in BGR; everything in this project is RGB)."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray


def encode_jpeg(rgb: NDArray[np.uint8], quality: int = 80) -> bytes:
    """JPEG bytes of an (H, W, 3) RGB uint8 image; quality in [0, 100]. Raises ValueError."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])  # fmt: skip
    if not ok:
        raise ValueError(f"JPEG encoding failed for an image of shape {rgb.shape}")
    return bytes(buf.tobytes())
