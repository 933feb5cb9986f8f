"""The per-frame paths that ``sphstereo bench`` times, each as one callable.

A path takes a fisheye pair (uint8 RGB numpy arrays) and returns the
disparity (``(H, W)`` float32, NaN invalid) and seconds per stage. Three kinds:

- :class:`PipelinePath`: ``StereoPipeline``, the CPU path (and RAFT through numpy);
- :class:`DevicePath`: ``DevicePipeline``, the whole frame on a torch device;
- :class:`BaselinePath`: the plain recipe as published, the reference of
  ``--baseline``: cv2 remapping with float maps copied into fresh arrays each
  frame, fresh tensors uploaded per image, torchvision's RAFT forward in fp32
  with 20 iterations (one call per direction, every iteration upsampled), the
  flow downloaded, EACS and range in numpy on the host. Nothing is reused
  between frames but the maps and the model.
"""
from __future__ import annotations

import time

import cv2
import numpy as np

from ..config import DepthConfig, EacsConfig
from ..disparity.eacs import select_disparity
from ..geometry.erp import build_maps
from ..geometry.triangulation import max_disparity_map, range_from_disparity

#: Iterations of the published recipe (RAFT's evaluation setting on Sintel/KITTI).
BASELINE_ITERATIONS = 20


class PipelinePath:
    """``StereoPipeline`` (any backend): its own stage timings."""

    def __init__(self, pipeline):
        self.pipeline = pipeline

    def __call__(self, image0, image1):
        result = self.pipeline(image0, image1)
        return result.disparity, dict(result.timings)


class DevicePath:
    """``DevicePipeline``: upload, device work and download timed by the pipeline.

    ``stage``, ``upload`` and ``download`` are reported together as ``transfer``;
    the range is part of ``eacs`` (one packed device step).
    """

    def __init__(self, pipeline):
        self.pipeline = pipeline

    def __call__(self, image0, image1):
        result = self.pipeline(image0, image1)
        timings = dict(result.timings)
        timings['transfer'] = sum(timings.pop(k, 0.0) for k in ('stage', 'upload', 'download'))
        return result.disparity, timings


class BaselinePath:
    """The published recipe (module docstring) with a torchvision RAFT model.

    Args:
        rig: the rig; model: torchvision RAFT (eval, on ``device``); device: torch device.
        eacs, depth: EACS and depth settings, the same as the path it is compared with
            (default: the pipeline's); the speckle filter is not applied.
    """

    def __init__(self, *, rig, model, device, eacs: EacsConfig = EacsConfig(),
                 depth: DepthConfig = DepthConfig()):
        self.rig, self.model, self.device = rig, model, device
        self.maps = build_maps(rig)
        self.consistency_check = eacs.consistency_check
        min_range_m = depth.min_range_m
        self.eacs = dict(consistency_px=eacs.consistency_px,
                         negative_tolerance_px=eacs.negative_tolerance_px,
                         max_disparity_px=max_disparity_map(rig.erp, rig.baseline,
                                                            min_range_m))

    def __call__(self, image0, image1):
        from ..disparity.flow.raft import plain_raft_flows

        t0 = time.perf_counter()
        erps = []
        for cam, image in enumerate((image0, image1)):
            map_xy = np.array(self.maps.camera(cam)[0])  # a fresh copy, as rebuilt per frame
            erps.append(cv2.remap(image, map_xy, None, cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=0))
        t1 = time.perf_counter()
        flows = plain_raft_flows(self.model, *erps, device=self.device,
                                 iterations=BASELINE_ITERATIONS,
                                 backward=self.consistency_check)
        t2 = time.perf_counter()
        eacs = select_disparity(flows[0], axis=self.rig.erp.disparity_axis,
                                in_view=self.maps.valid,
                                backward_flow=flows[1] if self.consistency_check else None,
                                **self.eacs)
        t3 = time.perf_counter()
        range_from_disparity(eacs.disparity, self.rig.erp, self.rig.baseline)
        t4 = time.perf_counter()
        return eacs.disparity, {'rectify': t1 - t0, 'flow': t2 - t1, 'eacs': t3 - t2,
                                'range': t4 - t3, 'total': t4 - t0}
