"""Per-size buffers and stage clocks of the device path (``device_pipeline``).

Everything that lives from frame to frame: host staging buffers (pinned on
CUDA, so that uploads and the download run as non-blocking DMA copies), the
device copies of the inputs, the packed output and, where CUDA graphs are on,
the captured graph. Nothing here touches ``torch.cuda`` unless the device is
a CUDA device.
"""
from __future__ import annotations

import time

import numpy as np
import torch


class FrameBuffers:
    """Buffers for one input layout (the two image shapes) and one output size.

    Args:
        shapes: the two uint8 input shapes, ``(h, w)`` or ``(h, w, 3)``.
        out_numel: float32 values of the packed output.
        device: a ``torch.device``.

    Attributes:
        host_in, device_in: lists of two uint8 tensors; the same tensors on the CPU.
        host_out, device_out: ``(out_numel,)`` float32; the same tensor on the CPU.
        graph: the captured ``torch.cuda.CUDAGraph``, or None.
    """

    def __init__(self, shapes, out_numel: int, device: torch.device):
        cuda = device.type == 'cuda'
        self.shapes, self.device = tuple(tuple(s) for s in shapes), device
        self.host_in = [torch.empty(s, dtype=torch.uint8, pin_memory=cuda) for s in self.shapes]
        self.device_in = ([torch.empty(s, dtype=torch.uint8, device=device) for s in self.shapes]
                          if cuda else self.host_in)
        self.host_out = torch.empty(out_numel, dtype=torch.float32, pin_memory=cuda)
        self.device_out = (torch.empty(out_numel, dtype=torch.float32, device=device)
                           if cuda else self.host_out)
        self.host_views = [t.numpy() for t in self.host_in]
        self.graph = None

    def matches(self, shapes) -> bool:
        return self.shapes == tuple(tuple(s) for s in shapes)

    def stage(self, images) -> None:
        """Copy the numpy images into the host buffers (they may be read-only views)."""
        for view, image in zip(self.host_views, images):
            np.copyto(view, image)

    def upload(self) -> None:
        """Host -> device, non-blocking (a no-op on the CPU)."""
        if self.device.type == 'cuda':
            for source, target in zip(self.host_in, self.device_in):
                target.copy_(source, non_blocking=True)

    def download(self) -> None:
        """Device -> host, non-blocking (a no-op on the CPU); `StageClock.finish` waits."""
        if self.device.type == 'cuda':
            self.host_out.copy_(self.device_out, non_blocking=True)


class StageClock:
    """Stage durations: CUDA events on a CUDA device (no host syncs), else wall time.

    ``mark(name)`` ends the stage ``name`` (it starts at the previous mark or at
    ``start()``); ``finish()`` waits for the device and returns seconds per stage.
    """

    def __init__(self, device: torch.device):
        self.cuda = device.type == 'cuda'
        self._device = device
        self._marks: list = []

    def start(self) -> None:
        self._marks = [('', self._now())]

    def mark(self, name: str) -> None:
        self._marks.append((name, self._now()))

    def _now(self):
        if not self.cuda:
            return time.perf_counter()
        event = torch.cuda.Event(enable_timing=True)
        event.record(torch.cuda.current_stream(self._device))  # the work's device, not
        return event                                            # the current one

    def finish(self) -> dict:
        if not self.cuda:
            return {name: t - self._marks[i][1] for i, (name, t) in enumerate(self._marks[1:])}
        self._marks[-1][1].synchronize()
        return {name: self._marks[i][1].elapsed_time(event) / 1e3
                for i, (name, event) in enumerate(self._marks[1:])}
