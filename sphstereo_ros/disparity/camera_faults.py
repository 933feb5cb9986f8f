"""Cameras whose images say nothing: a blinded lens (a cap, a cover, darkness) and one
camera's image on both topics (a duplicated or frozen driver).

The flow of such a pair is zero, and zero disparity reads as free space far away: a
robot would drive into whatever the camera cannot see. :func:`camera_fault` names the
fault of one rectified pair; the host pipeline (:class:`~sphstereo_ros.disparity.pipeline.
StereoPipeline`) then marks every pixel of that frame invalid (holes, not free space) and
says why (``PipelineResult.fault``), and the node reports it as an ERROR on /diagnostics.
The device path does not check yet (docs/gpu.md). It looks at each ERP image averaged
over 4 x 4 pixels (sensor noise of a covered lens averages out, texture stays; about
0.5 ms at 640 x 640).
"""
from __future__ import annotations

import cv2
import numpy as np

from .flow.base import TEXTURE_ENERGY, texture_energy, to_gray

#: A camera is blinded when less than this share of the pixels it sees has texture, on
#: its ERP image averaged over FACTOR x FACTOR pixels. On the standard benchmark the
#: weakly textured frames have 16-41 %; a dark covered lens with sensor noise of 4 grey
#: levels 1.2 % (of 8 grey levels: 96 %, not caught).
BLIND_SHARE = 0.02
FACTOR = 4
#: The two images are one camera's when they differ by less than this mean absolute grey
#: level over the pixels both see (two real cameras differ by 3 and more: noise, gain,
#: parallax).
SAME_GREY = 0.5


def camera_fault(erp0: np.ndarray, erp1: np.ndarray, in_view: np.ndarray) -> str | None:
    """The fault of a rectified pair, or None.

    Args:
        erp0, erp1: uint8 (H, W) grey or (H, W, 3) RGB ERP images.
        in_view: bool (H, W), where both cameras see the grid.

    Returns:
        ``'cam0 blinded: ...'``, ``'cam1 blinded: ...'`` or ``'cam0 and cam1 send the same
        image: ...'``; None for a pair that can be matched.
    """
    height, width = in_view.shape
    size = (max(1, width // FACTOR), max(1, height // FACTOR))
    view = cv2.resize(in_view.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
    if not view.any():
        return None
    greys = [cv2.resize(to_gray(np.ascontiguousarray(erp)), size, interpolation=cv2.INTER_AREA)
             for erp in (erp0, erp1)]
    for cam, grey in enumerate(greys):
        share = float((texture_energy(grey, window=5)[view] > TEXTURE_ENERGY).mean())
        if share < BLIND_SHARE:
            return (f'cam{cam} blinded: {share:.1%} of what it sees has texture (a covered '
                    'or dark lens?)')
    difference = float(np.abs(greys[0].astype(np.int16) - greys[1])[view].mean())
    if difference < SAME_GREY:
        return (f'cam0 and cam1 send the same image (mean difference {difference:.2f} grey '
                'levels): a duplicated or frozen camera')
    return None
