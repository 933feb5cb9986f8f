"""Cameras whose images say nothing: a blinded lens (a cap, a cover, darkness) and one
camera's image on both topics (a duplicated or frozen driver).

The flow of such a pair is zero, and zero disparity reads as free space far away: a
robot would drive into whatever the camera cannot see. :func:`camera_fault` names the
fault of one rectified pair; the pipeline then marks every pixel of that frame invalid
(holes, not free space) and says why (``PipelineResult.fault``), and the node reports it
as an ERROR on /diagnostics. It looks at every second pixel of each ERP image (about
0.5 ms at 640 x 640).
"""
from __future__ import annotations

import numpy as np

from .flow.base import gradient_energy, to_gray

#: A pixel has texture where the mean squared grey-level gradient over 9 x 9 pixels
#: (both directions added) is above this (as ``flow.dis.seed_texture``).
TEXTURE_ENERGY = 50.0
#: A camera is blinded when less than this share of the pixels it sees has texture. On
#: the standard benchmark the weakly textured frames have 13-25 %, a capped lens with
#: sensor noise of 2 grey levels 0.6 %.
BLIND_SHARE = 0.02
#: The two images are one camera's when they differ by less than this mean absolute grey
#: level over the pixels both see (two real cameras differ by 3 and more: noise, gain,
#: parallax).
SAME_GREY = 0.5
STEP = 2


def camera_fault(erp0: np.ndarray, erp1: np.ndarray, in_view: np.ndarray) -> str | None:
    """The fault of a rectified pair, or None.

    Args:
        erp0, erp1: uint8 (H, W) grey or (H, W, 3) RGB ERP images.
        in_view: bool (H, W), where both cameras see the grid.

    Returns:
        ``'cam0 blinded: ...'``, ``'cam1 blinded: ...'`` or ``'cam0 and cam1 send the same
        image: ...'``; None for a pair that can be matched.
    """
    view = in_view[::STEP, ::STEP]
    if not view.any():
        return None
    greys = [to_gray(np.ascontiguousarray(erp[::STEP, ::STEP])) for erp in (erp0, erp1)]
    for cam, grey in enumerate(greys):
        energy = gradient_energy(grey, dx=1, dy=0) + gradient_energy(grey, dx=0, dy=1)
        share = float((energy[view] > TEXTURE_ENERGY).mean())
        if share < BLIND_SHARE:
            return (f'cam{cam} blinded: {share:.1%} of what it sees has texture (a covered '
                    'or dark lens?)')
    difference = float(np.abs(greys[0].astype(np.int16) - greys[1])[view].mean())
    if difference < SAME_GREY:
        return (f'cam0 and cam1 send the same image (mean difference {difference:.2f} grey '
                'levels): a duplicated or frozen camera')
    return None
