"""RAFT correlation computed on the fly: no all-pairs volume in memory.

A drop-in replacement of torchvision's ``CorrBlock`` (and of
:class:`~sphstereo_ros.device.corr.FullCorrBlock`), in the spirit of the original
RAFT's "alternate" correlation. Level ``k`` of the pyramid is
``fmap1 . avg_pool_k(fmap2) / sqrt(C)`` and bilinear interpolation is linear, so
a lookup around centroid ``c`` needs only the pooled features of the second
image at the ``(2r + 2)^2`` integer taps around ``c``: they are gathered and
dotted with the first image's feature, chunk by chunk of pixels. The pyramid
is then the pooled feature maps, ``4/3 * C * h * w`` values instead of
``4/3 * (h * w)^2``: at 1600 x 1600 (200 x 200 features, C = 256) about 55 MB
in float32 instead of 8.5 GB. The price is more memory traffic per lookup;
docs/gpu.md, "Correlation", says when to choose which.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from .corr import (centroid_rows, check_feature_maps, features_as_rows, interpolate_window,
                   window_taps)

#: Default bound of the gathered features of one chunk, bytes.
CHUNK_BYTES = 256 * 2 ** 20


class LowMemCorrBlock(torch.nn.Module):
    """Correlation features from feature maps, computed per lookup.

    Args:
        num_levels: pyramid levels (torchvision: 4).
        radius: lookup radius ``r`` (raft_large: 4, raft_small: 3).
        chunk_bytes: upper bound of the gathered features of one chunk of pixels,
            bytes; smaller saves memory, larger saves kernel launches.
    """

    def __init__(self, *, num_levels: int = 4, radius: int = 4, chunk_bytes: int = CHUNK_BYTES):
        super().__init__()
        if not (isinstance(chunk_bytes, int) and chunk_bytes > 0):
            raise ValueError(f'chunk_bytes must be a positive int, got {chunk_bytes!r}')
        self.num_levels, self.radius = int(num_levels), int(radius)
        self.chunk_bytes = chunk_bytes
        self.out_channels = self.num_levels * (2 * self.radius + 1) ** 2
        self._rows: torch.Tensor | None = None
        self._targets: list[torch.Tensor] = []
        self._sizes: list[tuple[int, int]] = []

    def build_pyramid(self, fmap1: torch.Tensor, fmap2: torch.Tensor) -> None:
        """Keep ``fmap1`` (scaled) and the pooled levels of ``fmap2``.

        Args:
            fmap1, fmap2: ``(B, C, h, w)`` feature maps (torchvision's encoder output).
        """
        check_feature_maps(fmap1, fmap2, self.num_levels)
        self._rows = features_as_rows(fmap1) * fmap1.shape[1] ** -0.5
        self._targets, self._sizes = [], []
        for level in range(self.num_levels):
            if level:
                fmap2 = F.avg_pool2d(fmap2, kernel_size=2, stride=2)
            # (B * h_k * w_k, C): one row per pixel, so a tap is one row index.
            self._targets.append(features_as_rows(fmap2).reshape(-1, fmap2.shape[1]))
            self._sizes.append(tuple(fmap2.shape[-2:]))

    def build_pair(self, fmap0: torch.Tensor, fmap1: torch.Tensor) -> None:
        """``build_pyramid(cat([f0, f1]), cat([f1, f0]))``: forward and backward in one batch."""
        self.build_pyramid(torch.cat([fmap0, fmap1]), torch.cat([fmap1, fmap0]))

    def pyramid_bytes(self) -> int:
        """Bytes held between lookups (the scaled first map and the pooled levels)."""
        tensors = ([self._rows] if self._rows is not None else []) + self._targets
        return sum(t.numel() * t.element_size() for t in tensors)

    def index_pyramid(self, centroids_coords: torch.Tensor) -> torch.Tensor:
        """Correlation features ``(B, out_channels, h, w)`` float32 around the centroids.

        Args:
            centroids_coords: ``(B, 2, h, w)`` positions ``(x, y)`` in level-0 pixels
                of the second image, for every pixel of the first.
        """
        if self._rows is None:
            raise ValueError('index_pyramid: build_pyramid (or build_pair) was not called')
        batch, _, h, w = centroids_coords.shape
        if batch * h * w != self._rows.shape[0] * self._rows.shape[1]:
            raise ValueError(f'centroids_coords: expected {tuple(self._rows.shape[:2])} '
                             f'(batch, pixels), got {tuple(centroids_coords.shape)}')
        coords = centroid_rows(centroids_coords)
        rows = self._rows.reshape(-1, self._rows.shape[-1])
        features = [self._level(level, coords, rows, batch) for level in range(self.num_levels)]
        out = torch.cat(features, dim=-1).view(batch, h, w, self.out_channels)
        return out.permute(0, 3, 1, 2).contiguous()

    def _level(self, level: int, coords: torch.Tensor, rows: torch.Tensor,
               batch: int) -> torch.Tensor:
        """``(B * h * w, (2r + 1)^2)`` features of one level, chunk by chunk."""
        size, targets = self._sizes[level], self._targets[level]
        per_batch = size[0] * size[1]
        pixels = rows.shape[0] // batch
        taps_count = (2 * self.radius + 2) ** 2
        chunk = max(1, self.chunk_bytes // (taps_count * rows.shape[1] * rows.element_size()))
        out = []
        for start in range(0, rows.shape[0], chunk):
            part = slice(start, min(start + chunk, rows.shape[0]))
            taps = window_taps(coords[part] / 2 ** level, size, self.radius)
            # Row of batch b's pooled map: b * h_k * w_k + tap.
            owner = torch.arange(part.start, part.stop, device=rows.device) // pixels
            index = taps.index + (owner * per_batch)[:, None, None]
            picked = targets.index_select(0, index.reshape(-1))
            picked = picked.view(index.shape[0], taps_count, -1)
            dots = torch.bmm(picked, rows[part, :, None])[..., 0]
            out.append(interpolate_window(dots.view(taps.index.shape), taps))
        return torch.cat(out)
