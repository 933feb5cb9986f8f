"""torchvision RAFT's forward pass, rewritten for inference on the device path.

Same weights and the same final flow as ``model(image1, image2)[-1]``, with
three differences that only save work:

- the forward and the backward flow of a pair run as one batch of the update
  block, while each encoder sees each image once (torchvision's feature
  encoder uses instance norm and its context encoder batch norm in eval mode:
  both treat batch entries independently, so the features are the same);
- the correlation block is :class:`~sphstereo_ros.device.corr.FullCorrBlock`
  (pyramid in the working dtype, backward level 0 shared as a transpose) or
  :class:`~sphstereo_ros.device.corr_lowmem.LowMemCorrBlock` (no volume);
- the convex upsampling (and its mask) runs once, after the last iteration,
  instead of after every one: the returned flow depends only on the last.

Inputs are already normalised and padded (see ``raft.pad_to_multiple``).
"""
from __future__ import annotations

import torch
from torchvision.models.optical_flow._utils import upsample_flow

from .corr import FullCorrBlock
from .corr_lowmem import CHUNK_BYTES, LowMemCorrBlock

CORR_BLOCKS = ('full', 'lowmem')
#: ``torch.compile`` backend used by ``compile=True`` (tests may swap in 'eager').
COMPILE_BACKEND = 'inductor'


def make_corr_block(kind: str, *, num_levels: int, radius: int,
                    chunk_bytes: int = CHUNK_BYTES) -> torch.nn.Module:
    """``FullCorrBlock`` for ``'full'``, ``LowMemCorrBlock`` for ``'lowmem'``."""
    if kind == 'full':
        return FullCorrBlock(num_levels=num_levels, radius=radius)
    if kind == 'lowmem':
        return LowMemCorrBlock(num_levels=num_levels, radius=radius, chunk_bytes=chunk_bytes)
    raise ValueError(f'corr must be one of {CORR_BLOCKS}, got {kind!r}')


def full_pyramid_bytes(height: int, width: int, *, num_levels: int = 4, itemsize: int = 4,
                       both_directions: bool = True) -> int:
    """Bytes of ``FullCorrBlock``'s pyramid for a padded ``height x width`` input.

    Level 0 holds ``(h w)^2`` values at 1/8 resolution, level ``k`` ``(h w) (h_k w_k)``;
    a pair shares level 0 and doubles the others.
    """
    h, w = height // 8, width // 8
    levels = []
    for _ in range(num_levels):
        levels.append(h * w)
        h, w = h // 2, w // 2
    pixels = levels[0]
    coarse = sum(pixels * n for n in levels[1:])
    return itemsize * (pixels * levels[0] + (2 if both_directions else 1) * coarse)


class RaftInference(torch.nn.Module):
    """Inference-only RAFT over the submodules of a torchvision RAFT model.

    Args:
        model: a torchvision ``RAFT`` (``raft_large`` / ``raft_small``), weights loaded.
        iterations: recurrent refinement steps, >= 1.
        corr: ``'full'`` or ``'lowmem'`` (see the module docstring).
        chunk_bytes: ``LowMemCorrBlock``'s bound per chunk, bytes.
        compile: ``torch.compile`` the encoders, the update block and the mask
            predictor (fixed shapes: a new input size compiles again).
    """

    def __init__(self, model: torch.nn.Module, *, iterations: int, corr: str = 'full',
                 chunk_bytes: int = CHUNK_BYTES, compile: bool = False):
        super().__init__()
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
            raise ValueError(f'iterations must be an int >= 1, got {iterations!r}')
        self.iterations = iterations
        self.feature_encoder = model.feature_encoder
        self.context_encoder = model.context_encoder
        self.update_block = model.update_block
        self.mask_predictor = model.mask_predictor
        self.corr_block = make_corr_block(corr, num_levels=model.corr_block.num_levels,
                                          radius=model.corr_block.radius,
                                          chunk_bytes=chunk_bytes)
        self.corr = corr
        if compile:
            # The networks are pure functions of their inputs; the correlation
            # lookup (a few gathers over state built per frame) stays eager.
            for name in ('feature_encoder', 'context_encoder', 'update_block', 'mask_predictor'):
                module = getattr(self, name)
                if module is not None:
                    setattr(self, name, torch.compile(module, dynamic=False,
                                                      backend=COMPILE_BACKEND))

    def forward(self, images0: torch.Tensor, images1: torch.Tensor, *,
                both_directions: bool = False) -> torch.Tensor:
        """Flow from images0 to images1 (and back, if ``both_directions``).

        Args:
            images0, images1: ``(B, 3, H, W)`` float images normalised to [-1, 1],
                ``H`` and ``W`` multiples of 8 and >= 128.

        Returns:
            ``(B, 2, H, W)`` float32 flow in pixels, or ``(2B, 2, H, W)``: the forward
            flows, then the flows from images1 back to images0.
        """
        if images0.shape != images1.shape or images0.dim() != 4 or images0.shape[1] != 3:
            raise ValueError(f'images must be two (B, 3, H, W) tensors of one shape, got '
                             f'{tuple(images0.shape)} and {tuple(images1.shape)}')
        if images0.shape[-2] % 8 or images0.shape[-1] % 8:
            raise ValueError(f'image height and width must be multiples of 8, got '
                             f'{tuple(images0.shape[-2:])}')
        fmap0, fmap1, hidden, context = self._encode(images0, images1, both_directions)
        if both_directions:
            self.corr_block.build_pair(fmap0, fmap1)
        else:
            self.corr_block.build_pyramid(fmap0, fmap1)
        batch, _, h, w = hidden.shape
        coords0 = _coords_grid(batch, h, w, device=hidden.device)
        coords1 = coords0
        for _ in range(self.iterations):
            hidden, coords1 = self._step(hidden, context, coords0, coords1)
        up_mask = None if self.mask_predictor is None else self.mask_predictor(hidden)
        return upsample_flow(flow=coords1 - coords0, up_mask=up_mask).float()

    def _encode(self, images0, images1, both_directions: bool):
        fmaps = self.feature_encoder(torch.cat([images0, images1]))
        fmap0, fmap1 = fmaps.chunk(2)
        context_out = self.context_encoder(torch.cat([images0, images1])
                                           if both_directions else images0)
        size = self.update_block.hidden_state_size
        hidden, context = context_out.split([size, context_out.shape[1] - size], dim=1)
        return fmap0, fmap1, torch.tanh(hidden), torch.relu(context)

    def _step(self, hidden, context, coords0, coords1):
        corr_features = self.corr_block.index_pyramid(coords1)
        hidden, delta_flow = self.update_block(hidden, context, corr_features, coords1 - coords0)
        return hidden, coords1 + delta_flow


def _coords_grid(batch: int, h: int, w: int, *, device) -> torch.Tensor:
    """``(B, 2, h, w)`` float32 pixel coordinates ``(x, y)``, made on ``device``.

    torchvision builds them on the CPU and copies them over, a host round trip
    that a CUDA graph cannot capture.
    """
    ys, xs = torch.meshgrid(torch.arange(h, device=device, dtype=torch.float32),
                            torch.arange(w, device=device, dtype=torch.float32), indexing='ij')
    return torch.stack([xs, ys])[None].expand(batch, -1, -1, -1)
