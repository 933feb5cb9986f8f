"""ERP remapping with ``torch.nn.functional.grid_sample`` on tensors on a device.

The GPU path keeps images on the device from upload to disparity: the float32
maps of :func:`sphstereo_ros.geometry.erp.build_maps` become a normalised sampling grid
once, and every frame is one ``grid_sample`` call. Imported only where torch is
wanted, so the rest of the library never needs it.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from ..geometry.erp import ErpMaps


def sampling_grid(map_xy: np.ndarray, source_size, *, device='cpu',
                  dtype=torch.float32) -> torch.Tensor:
    """``(1, H, W, 2)`` grid for ``grid_sample(..., align_corners=True)``.

    Args:
        map_xy: ``(H, W, 2)`` source pixel coordinates ``(u, v)``, integer = pixel
            centre (``-1`` or any out-of-image value where invalid).
        source_size: ``(width, height)`` of the source image in pixels.
    """
    width, height = source_size
    grid = np.empty_like(map_xy, dtype=np.float32)
    # align_corners=True puts -1 and +1 on the centres of the first and last pixels.
    grid[..., 0] = 2.0 * map_xy[..., 0] / max(width - 1, 1) - 1.0
    grid[..., 1] = 2.0 * map_xy[..., 1] / max(height - 1, 1) - 1.0
    return torch.from_numpy(grid)[None].to(device=device, dtype=dtype)


class TorchRemapper:
    """Remaps camera images onto the ERP grid with ``grid_sample``.

    Args:
        maps: the rig's :class:`~sphstereo_ros.geometry.erp.ErpMaps`.
        source_sizes: ``((w0, h0), (w1, h1))`` of the two camera images.
        device: torch device for the grids and the work.
    """

    def __init__(self, *, maps: ErpMaps, source_sizes, device='cpu'):
        self.device = torch.device(device)
        self._wrap = [maps.wrap0, maps.wrap1]
        self._grids = []
        for cam in (0, 1):
            map_xy, (width, height) = maps.camera(cam)[0], source_sizes[cam]
            if self._wrap[cam]:
                # A 360 source is sampled from a copy padded by one column on each
                # side, so that the seam interpolates like cv2's BORDER_WRAP.
                map_xy, width = map_xy + np.array([1.0, 0.0], np.float32), width + 2
            self._grids.append(sampling_grid(map_xy, (width, height), device=self.device))

    def __call__(self, image: torch.Tensor, cam: int) -> torch.Tensor:
        """Remap ``(B, C, h, w)`` (or ``(C, h, w)``) float images of camera ``cam``.

        Returns:
            ``(B, C, H, W)`` float ERP images, same dtype, 0 where invalid.
        """
        if cam not in (0, 1):
            raise ValueError(f'cam: expected 0 or 1, got {cam!r}')
        if image.dim() == 3:
            image = image[None]
        if image.dim() != 4 or image.dtype not in (torch.float32, torch.float64):
            # not half precision either: its sampling grid would be off by up to 0.8 px
            # at 1600 columns (a step of 2**-10 near the edges)
            raise ValueError(f'image: expected a float32 or float64 (B, C, h, w) tensor, '
                             f'got {tuple(image.shape)} {image.dtype}')
        grid = self._grids[cam].to(image.dtype).expand(image.shape[0], -1, -1, -1)
        if self._wrap[cam]:
            image = torch.cat([image[..., -1:], image, image[..., :1]], dim=-1)
        return F.grid_sample(image, grid, mode='bilinear', padding_mode='zeros',
                             align_corners=True)
