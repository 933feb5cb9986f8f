"""Pictures for people: colour-mapped disparity and error maps (BGR uint8 for cv2)."""
from __future__ import annotations

import cv2
import numpy as np


def colour_disparity(disparity: np.ndarray, *, max_px: float = None) -> np.ndarray:
    """``(H, W, 3)`` BGR uint8 turbo colour map of a disparity map; NaN in black.

    Args:
        disparity: ``(H, W)`` pixels, NaN where invalid.
        max_px: disparity shown in the hottest colour; default the 99th
            percentile of the valid values.
    """
    disparity = np.asarray(disparity, np.float32)
    valid = np.isfinite(disparity)
    if max_px is None:
        max_px = float(np.percentile(disparity[valid], 99)) if valid.any() else 1.0
    scaled = np.clip(np.nan_to_num(disparity) / max(max_px, 1e-6), 0, 1)
    picture = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    picture[~valid] = 0
    return picture


def colour_error(error: np.ndarray, *, max_px: float = 3.0) -> np.ndarray:
    """``(H, W, 3)`` BGR uint8 of ``|error|`` from black (0) to white (``max_px`` or more);
    NaN (not scored) in dark blue."""
    error = np.abs(np.asarray(error, np.float32))
    scored = np.isfinite(error)
    scaled = np.clip(np.nan_to_num(error) / max_px, 0, 1)
    picture = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)
    picture[~scored] = (60, 20, 0)
    return picture
