"""RAFT correlation pyramid kept in the working dtype, with a gather-based lookup.

A drop-in replacement of torchvision's ``CorrBlock`` (``raft.py``): same methods
``build_pyramid(fmap1, fmap2)`` and ``index_pyramid(centroids_coords)``, same
``out_channels`` and the same order of the output channels, so the pretrained
update block reads it unchanged. Two things differ, both for the GPU path:

- Level ``k`` of the pyramid is built as ``fmap1 . avg_pool_k(fmap2) / sqrt(C)``:
  by linearity this equals torchvision's pooled all-pairs volume, but it needs
  no full-size temporary for the scaling and no pooling pass over the volume.
- The lookup gathers the ``(2r + 2)^2`` integer taps around each centroid from
  the stored dtype and interpolates them in float32. torchvision calls
  ``grid_sample``, which autocast runs in float32: under fp16/bf16 it would
  copy each whole level to float32 on every iteration (6.4 GB at level 0 for
  a 1600 x 1600 image).

:meth:`FullCorrBlock.build_pair` serves the forward and the backward flow of one
pair in one batch; level 0 of the backward direction is the transpose of the
forward one, so it is stored once (docs/gpu.md, "Correlation").
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


def check_feature_maps(fmap1: torch.Tensor, fmap2: torch.Tensor, num_levels: int) -> None:
    """``ValueError`` unless the maps have one shape, big enough for ``num_levels`` levels.

    The coarsest level must keep at least 2 pixels per side (torchvision's rule).
    """
    if fmap1.shape != fmap2.shape or fmap1.dim() != 4:
        raise ValueError(f'feature maps must be (B, C, h, w) of one shape, got '
                         f'{tuple(fmap1.shape)} and {tuple(fmap2.shape)}')
    smallest = 2 * 2 ** (num_levels - 1)
    if min(fmap1.shape[-2:]) < smallest:
        raise ValueError(f'feature maps must be at least {smallest} pixels on each side for '
                         f'{num_levels} levels, got {tuple(fmap1.shape[-2:])}')


@dataclass(frozen=True)
class Taps:
    """The integer taps of a lookup window at one level, for ``N`` centroids.

    Attributes:
        index: ``(N, S, S)`` int64 flat pixel index ``y * w + x`` (clamped into the
            level), ``S = 2r + 2``; first axis of the window is y, second x.
        inside: ``(N, S, S)`` bool, False where the tap lies outside the level.
        fx, fy: ``(N, 1, 1)`` float32 fractional parts of the centroid.
    """

    index: torch.Tensor
    inside: torch.Tensor
    fx: torch.Tensor
    fy: torch.Tensor


def window_taps(coords: torch.Tensor, size: tuple[int, int], radius: int) -> Taps:
    """Taps of the ``(2r + 1)^2`` window around each centroid.

    Args:
        coords: ``(N, 2)`` float centroids ``(x, y)`` in pixels of this level.
        size: ``(h, w)`` of the level.
        radius: ``r``.
    """
    h, w = size
    coords = coords.float()
    # Far outside, every tap is outside: clamping there keeps int64 finite and
    # changes nothing (zero padding). NaN becomes the clamp bound as well.
    x = torch.nan_to_num(coords[:, 0], nan=-radius - 2.0).clamp(-radius - 2.0, w + radius + 1.0)
    y = torch.nan_to_num(coords[:, 1], nan=-radius - 2.0).clamp(-radius - 2.0, h + radius + 1.0)
    x0, y0 = torch.floor(x), torch.floor(y)
    offsets = torch.arange(-radius, radius + 2, device=coords.device)
    xs = x0.long()[:, None] + offsets
    ys = y0.long()[:, None] + offsets
    inside = (((ys >= 0) & (ys < h))[:, :, None]) & (((xs >= 0) & (xs < w))[:, None, :])
    index = ys.clamp(0, h - 1)[:, :, None] * w + xs.clamp(0, w - 1)[:, None, :]
    return Taps(index=index, inside=inside, fx=(x - x0)[:, None, None],
                fy=(y - y0)[:, None, None])


def interpolate_window(values: torch.Tensor, taps: Taps) -> torch.Tensor:
    """``(N, (2r + 1)^2)`` float32 bilinear samples from ``(N, S, S)`` tap values.

    Outside taps count as 0, as ``grid_sample(padding_mode='zeros')`` does. The
    channels come x-major (``channel = ix * (2r + 1) + iy``): torchvision adds its
    ``meshgrid(..., indexing='ij')`` offsets with the first one on x.
    """
    v = torch.where(taps.inside, values.float(), 0.0)
    fx, fy = taps.fx, taps.fy
    top = v[:, :-1, :-1] * (1 - fx) + v[:, :-1, 1:] * fx
    bottom = v[:, 1:, :-1] * (1 - fx) + v[:, 1:, 1:] * fx
    window = top * (1 - fy) + bottom * fy  # (N, iy, ix)
    return window.transpose(1, 2).reshape(window.shape[0], -1)


def centroid_rows(centroids_coords: torch.Tensor) -> torch.Tensor:
    """``(B * h * w, 2)`` of ``(B, 2, h, w)`` centroids, batch-major, row-major."""
    return centroids_coords.permute(0, 2, 3, 1).reshape(-1, 2)


def features_as_rows(fmap: torch.Tensor) -> torch.Tensor:
    """``(B, h * w, C)`` of a ``(B, C, h, w)`` feature map."""
    return fmap.flatten(2).transpose(1, 2)


@dataclass(frozen=True)
class _Part:
    """The stored correlation of a run of batch entries at one level.

    ``storage`` holds ``vol[b, p, q]`` for ``p`` in the first image and ``q`` in
    the pooled second one; ``transposed`` parts read ``vol[b, q, p]`` instead.
    """

    storage: torch.Tensor
    transposed: bool


class FullCorrBlock(torch.nn.Module):
    """All-pairs correlation pyramid in the working dtype; see the module docstring.

    Args:
        num_levels: pyramid levels (torchvision: 4).
        radius: lookup radius ``r`` (raft_large: 4, raft_small: 3).
    """

    def __init__(self, *, num_levels: int = 4, radius: int = 4):
        super().__init__()
        self.num_levels, self.radius = int(num_levels), int(radius)
        self.out_channels = self.num_levels * (2 * self.radius + 1) ** 2
        self._levels: list[list[_Part]] = []
        self._sizes: list[tuple[int, int]] = []

    def build_pyramid(self, fmap1: torch.Tensor, fmap2: torch.Tensor) -> None:
        """Correlate every pixel of ``fmap1`` with every pixel of pooled ``fmap2``.

        Args:
            fmap1, fmap2: ``(B, C, h, w)`` feature maps (torchvision's encoder output).
        """
        check_feature_maps(fmap1, fmap2, self.num_levels)
        rows = features_as_rows(fmap1) * fmap1.shape[1] ** -0.5
        self._levels, self._sizes = [], []
        for pooled in self._pooled(fmap2):
            self._levels.append([_Part(torch.bmm(rows, pooled.flatten(2)), False)])
            self._sizes.append(tuple(pooled.shape[-2:]))

    def build_pair(self, fmap0: torch.Tensor, fmap1: torch.Tensor) -> None:
        """The pyramids of ``build_pyramid(cat([f0, f1]), cat([f1, f0]))``, level 0 stored once.

        Lookups then take centroids of batch ``2B``: the forward flows first.
        """
        check_feature_maps(fmap0, fmap1, self.num_levels)
        scale = fmap0.shape[1] ** -0.5
        rows0, rows1 = features_as_rows(fmap0) * scale, features_as_rows(fmap1) * scale
        self._levels, self._sizes = [], []
        for level, (pooled0, pooled1) in enumerate(zip(self._pooled(fmap0), self._pooled(fmap1))):
            forward = torch.bmm(rows0, pooled1.flatten(2))
            backward = (_Part(forward, True) if level == 0
                        else _Part(torch.bmm(rows1, pooled0.flatten(2)), False))
            self._levels.append([_Part(forward, False), backward])
            self._sizes.append(tuple(pooled0.shape[-2:]))

    def _pooled(self, fmap: torch.Tensor):
        for level in range(self.num_levels):
            if level:
                fmap = F.avg_pool2d(fmap, kernel_size=2, stride=2)
            yield fmap

    def pyramid_bytes(self) -> int:
        """Bytes the stored pyramid holds (level 0 shared by a pair counted once)."""
        seen = {id(p.storage): p.storage for parts in self._levels for p in parts}
        return sum(t.numel() * t.element_size() for t in seen.values())

    def index_pyramid(self, centroids_coords: torch.Tensor) -> torch.Tensor:
        """Correlation features ``(B, out_channels, h, w)`` float32 around the centroids.

        Args:
            centroids_coords: ``(B, 2, h, w)`` positions ``(x, y)`` in level-0 pixels
                of the second image, for every pixel of the first.
        """
        if not self._levels:
            raise ValueError('index_pyramid: build_pyramid (or build_pair) was not called')
        batch, _, h, w = centroids_coords.shape
        coords = centroid_rows(centroids_coords)
        features = []
        for level, parts in enumerate(self._levels):
            taps = window_taps(coords / 2 ** level, self._sizes[level], self.radius)
            features.append(self._gather(parts, taps, batch, h * w))
        out = torch.cat(features, dim=-1).view(batch, h, w, self.out_channels)
        return out.permute(0, 3, 1, 2).contiguous()

    def _gather(self, parts, taps: Taps, batch: int, pixels: int) -> torch.Tensor:
        counts = [p.storage.shape[0] for p in parts]
        if sum(counts) != batch:
            raise ValueError(f'centroids_coords: expected batch {sum(counts)}, got {batch}')
        index = taps.index.view(batch, pixels, -1)
        values, start = [], 0
        for part, count in zip(parts, counts):
            values.append(_take(part, index[start:start + count]))
            start += count
        values = torch.cat(values).view(taps.index.shape)
        return interpolate_window(values, taps)


def _take(part: _Part, index: torch.Tensor) -> torch.Tensor:
    """``vol[b, p, q]`` (or ``vol[b, q, p]``) for pixel ``p`` and tap ``q = index[b, p, :]``."""
    storage = part.storage
    count, rows, cols = storage.shape
    pixel = torch.arange(index.shape[1], device=index.device)[None, :, None]
    batch = torch.arange(count, device=index.device)[:, None, None] * (rows * cols)
    if part.transposed:
        flat = batch + index * cols + pixel
    else:
        flat = batch + pixel * cols + index
    return torch.take(storage, flat)
