"""EACS on tensors on a device: the semantics of
:func:`sphstereo_ros.disparity.eacs.select_disparity`.

docs/conventions.md, "Disparity and range". Every step is a fixed-shape tensor
operation (no boolean indexing, no ``.item()``): the result stays on the device
and the whole frame can be replayed as a CUDA graph. Imported only where torch
is wanted.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class EacsTensors:
    """Disparity and the orthogonal-channel figures of one frame, on the device.

    Attributes:
        disparity: ``(H, W)`` float32 pixels along the disparity axis, NaN where invalid.
        valid: ``(H, W)`` bool.
        occluded: ``(H, W)`` bool, rejected by the consistency check.
        orthogonal: ``(2,)`` float32 median and 95th percentile of ``|flow across
            the axis|`` over valid pixels, pixels (NaN if none is valid).
    """

    disparity: torch.Tensor
    valid: torch.Tensor
    occluded: torch.Tensor
    orthogonal: torch.Tensor


def select_disparity_torch(flow: torch.Tensor, *, axis: int, in_view: torch.Tensor,
                           negative_tolerance_px: float = 0.5,
                           backward_flow: torch.Tensor | None = None,
                           consistency_px: float = 1.0,
                           max_disparity_px: float = math.inf) -> EacsTensors:
    """Disparity ``d = -flow[axis]`` with its validity, as ``eacs.select_disparity``.

    Args:
        flow: ``(2, H, W)`` float flow from the cam0 ERP image to the cam1 one, pixels.
        axis: disparity axis, 0 (u, ``left_right``) or 1 (v, ``top_bottom``).
        in_view: ``(H, W)`` bool, True where both cameras see the ERP pixel.
        negative_tolerance_px: disparities in ``[-tol, 0)`` become 0; below, invalid.
        backward_flow: optional ``(2, H, W)`` flow from cam1 back to cam0 for the
            forward-backward check with tolerance ``consistency_px``.
        max_disparity_px: larger disparities are invalid.
    """
    if flow.dim() != 3 or flow.shape[0] != 2:
        raise ValueError(f'flow: expected shape (2, H, W), got {tuple(flow.shape)}')
    if axis not in (0, 1):
        raise ValueError(f'axis: expected 0 or 1, got {axis!r}')
    if tuple(in_view.shape) != tuple(flow.shape[1:]):
        raise ValueError(f'in_view: expected shape {tuple(flow.shape[1:])}, '
                         f'got {tuple(in_view.shape)}')
    flow = flow.float()
    disparity, across = -flow[axis], flow[1 - axis]
    valid = in_view & inside_image_torch(flow)  # False for non-finite flow too
    valid &= (disparity >= -negative_tolerance_px) & (disparity <= max_disparity_px)
    disparity = disparity.clamp_min(0.0)
    occluded = torch.zeros_like(valid)
    if backward_flow is not None:
        occluded = valid & ~consistent_torch(flow, backward_flow, threshold_px=consistency_px)
        valid = valid & ~occluded
    orthogonal = masked_percentiles(across.abs().reshape(-1), valid.reshape(-1), (50.0, 95.0))
    nan = torch.full_like(disparity, math.nan)
    return EacsTensors(disparity=torch.where(valid, disparity, nan), valid=valid,
                       occluded=occluded, orthogonal=orthogonal)


def inside_image_torch(flow: torch.Tensor) -> torch.Tensor:
    """``(H, W)`` bool: the target of the ``(2, H, W)`` flow lies inside the image, as
    ``eacs.inside_image``."""
    _, h, w = flow.shape
    columns = torch.arange(w, device=flow.device, dtype=torch.float32)[None, :]
    rows = torch.arange(h, device=flow.device, dtype=torch.float32)[:, None]
    u, v = columns + flow[0], rows + flow[1]
    return (u >= -0.5) & (u <= w - 0.5) & (v >= -0.5) & (v <= h - 0.5)


def consistent_torch(forward: torch.Tensor, backward: torch.Tensor, *,
                     threshold_px: float) -> torch.Tensor:
    """Forward-backward check ``|f(p) + b(p + f(p))| <= threshold_px``, ``(H, W)`` bool.

    As ``eacs.consistent`` (``cv2.remap`` with a far-off constant border): a
    round trip whose bilinear taps reach outside the image misses.

    Args:
        forward, backward: ``(2, H, W)`` flows, pixels.
    """
    if backward.shape != forward.shape:
        raise ValueError(f'backward_flow: expected shape {tuple(forward.shape)}, '
                         f'got {tuple(backward.shape)}')
    _, h, w = forward.shape
    forward = forward.float()
    ys, xs = torch.meshgrid(torch.arange(h, device=forward.device, dtype=torch.float32),
                            torch.arange(w, device=forward.device, dtype=torch.float32),
                            indexing='ij')
    target = torch.stack([xs, ys]) + torch.nan_to_num(forward, nan=-1e6)
    # align_corners=True: -1 and +1 are the centres of the first and last pixels,
    # as integer map values are pixel centres for cv2.remap.
    grid = torch.stack([2.0 * target[0] / max(w - 1, 1) - 1.0,
                        2.0 * target[1] / max(h - 1, 1) - 1.0], dim=-1)[None]
    # The ones channel carries the weight of the taps inside the image.
    source = torch.cat([torch.nan_to_num(backward.float(), nan=1e6),
                        torch.ones_like(backward[:1], dtype=torch.float32)])[None]
    sampled = F.grid_sample(source, grid, mode='bilinear', padding_mode='zeros',
                            align_corners=True)[0]
    miss = torch.linalg.vector_norm(forward + sampled[:2], dim=0)
    return torch.isfinite(miss) & (miss <= threshold_px) & (sampled[2] >= 1.0 - 1e-4)


def masked_percentiles(values: torch.Tensor, mask: torch.Tensor, q) -> torch.Tensor:
    """``np.percentile(values[mask], q)`` (linear interpolation) with fixed shapes.

    Args:
        values: ``(N,)`` float; mask: ``(N,)`` bool; q: percentiles in [0, 100].

    Returns:
        ``(len(q),)`` float32, NaN where the mask is empty.
    """
    ordered = torch.sort(torch.where(mask, values.float(), math.inf)).values
    count = mask.sum()
    last = (count - 1).clamp_min(0)
    # Built from the count on the device (no host tensor: a CUDA graph may capture this).
    position = torch.stack([last * (float(p) / 100.0) for p in q]).float()
    low = position.floor().long()
    high = torch.minimum(low + 1, last)
    low_value, high_value = ordered[low], ordered[high]
    result = low_value + (high_value - low_value) * (position - low)
    # Where low == high the difference is 0 (inf - inf never occurs: high < count).
    return torch.where(count > 0, torch.where(high == low, low_value, result),
                       torch.full_like(result, math.nan))
