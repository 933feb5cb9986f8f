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


def _labelled(image: np.ndarray, label: str, size: int) -> np.ndarray:
    """``image`` (grey or BGR) scaled to ``size x size`` BGR, with a caption on black."""
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    tile = cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA)
    scale = max(size / 512.0, 0.5)
    font, font_scale, thickness = cv2.FONT_HERSHEY_SIMPLEX, 0.6 * scale, 1
    (width, height), baseline = cv2.getTextSize(label, font, font_scale, thickness)
    cv2.rectangle(tile, (0, 0), (width + 12, height + baseline + 10), (0, 0, 0), cv2.FILLED)
    cv2.putText(tile, label, (6, height + 5), font, font_scale, (255, 255, 255), thickness,
                cv2.LINE_AA)
    return tile


def epipolar_lines(erp: np.ndarray, disparity_axis: int, *, count: int = 8,
                   colour=(0, 255, 0)) -> np.ndarray:
    """A copy of an ERP image with ``count`` epipolar lines: rows when the disparity
    runs along u (``disparity_axis`` 0, left_right), columns when along v (top_bottom)."""
    picture = cv2.cvtColor(erp, cv2.COLOR_GRAY2BGR) if erp.ndim == 2 else erp.copy()
    height, width = picture.shape[:2]
    for k in range(1, count + 1):
        if disparity_axis == 0:
            row = int(round(k * height / (count + 1)))
            picture[row, :] = colour
        else:
            col = int(round(k * width / (count + 1)))
            picture[:, col] = colour
    return picture


def overview(*, fisheye0, fisheye1, erp0, erp1, disparity, disparity_axis: int,
             ground_truth=None, max_disparity_px: float = None, tile: int = 384,
             title: str = '') -> np.ndarray:
    """One BGR picture of the whole pipeline, three rows of two tiles ``tile`` pixels wide:
    the fisheye pair, the rectified ERP pair with epipolar lines, and the disparity
    (turbo, invalid black) with its absolute error against ``ground_truth`` (0 black to
    3 px white, not scored dark blue) or, without ground truth, the validity mask.

    All images are BGR (or grey) uint8; ``disparity`` and ``ground_truth`` are ERP
    pixels with NaN where invalid or undefined.
    """
    if max_disparity_px is None and ground_truth is not None and np.isfinite(ground_truth).any():
        max_disparity_px = float(np.nanpercentile(ground_truth, 99))
    rows = [
        (_labelled(fisheye0, 'cam0 fisheye', tile), _labelled(fisheye1, 'cam1 fisheye', tile)),
        (_labelled(epipolar_lines(erp0, disparity_axis), 'cam0 ERP, epipolar lines', tile),
         _labelled(epipolar_lines(erp1, disparity_axis), 'cam1 ERP, epipolar lines', tile)),
    ]
    shown = colour_disparity(disparity, max_px=max_disparity_px)
    if ground_truth is not None:
        second = _labelled(colour_error(disparity - ground_truth), '|error| 0..3 px', tile)
    else:
        second = _labelled(np.where(np.isfinite(disparity), 255, 0).astype(np.uint8),
                           'valid', tile)
    rows.append((_labelled(shown, 'disparity (EACS)', tile), second))
    picture = np.vstack([np.hstack(row) for row in rows])
    if title:
        band = np.zeros((int(tile / 12), picture.shape[1], 3), np.uint8)
        cv2.putText(band, title, (8, int(tile / 12) - 9), cv2.FONT_HERSHEY_SIMPLEX,
                    0.5 * tile / 384, (255, 255, 255), 1, cv2.LINE_AA)
        picture = np.vstack([band, picture])
    return picture
