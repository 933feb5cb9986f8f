"""RAFT optical flow (Teed & Deng, ECCV 2020) through torchvision, with its preprocessing.

The network expects images in [-1, 1] whose height and width are multiples of 8; both
steps live here, outside the network: images are normalised, replicate-padded
(centred) to a multiple of 8 (and to at least 128 pixels, the smallest input torchvision's
correlation pyramid takes) and the flow is cropped back to the input size. The model
and its weights are built once, at construction; calls allocate only activations.
Weights come from a checkpoint file, torchvision's named weights, or (neither given)
random initialisation, which is good for shape tests only (`random_init` flags it).
"""
from __future__ import annotations

import contextlib
import logging
import os

import numpy as np
import torch
import torch.nn.functional as F

from ...schema import defaults
from . import raft_weights
from .base import FlowBackend, check_image_pair, check_option

_LOG = logging.getLogger(__name__)
#: The defaults of every option: the schema's ``flow.raft.*`` (sphstereo_ros.schema).
_D = defaults('flow.raft')
#: The schema's ``flow.raft.precision`` choices -> autocast dtypes (None: no autocast).
PRECISIONS = {'fp32': None, 'fp16': torch.float16, 'bf16': torch.bfloat16}
# The network works at 1/8 resolution, and torchvision refuses feature maps smaller than
# 16 pixels for its 4-level correlation pyramid: the padded input must be a multiple of 8
# and at least 8 * 16 pixels on each side.
_MULTIPLE = 8
_MIN_SIZE = 128


def resolve_device(device: str) -> str:
    """'cpu' or 'cuda:N' for device = 'auto' | 'cpu' | 'cuda' | 'cuda:N'.

    'auto' is 'cuda:0' where CUDA is available, else 'cpu'. ValueError for anything else,
    or for a CUDA device that does not exist.
    """
    if device == 'auto':
        return 'cuda:0' if torch.cuda.is_available() else 'cpu'
    if device == 'cpu':
        return device
    if not (isinstance(device, str) and (device == 'cuda' or device.startswith('cuda:'))):
        raise ValueError(f"device must be 'auto', 'cpu', 'cuda' or 'cuda:N', got {device!r}")
    index = device.partition(':')[2] or '0'
    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    if not (index.isdigit() and int(index) < count):
        raise ValueError(f'device {device!r} is not available: this machine has {count} CUDA '
                         "device(s); use 'cpu' or 'auto'")
    return f'cuda:{int(index)}'


def pad_to_multiple(images: torch.Tensor) -> tuple[torch.Tensor, tuple[int, int, int, int]]:
    """(B, C, H, W) images replicate-padded, centred, to a multiple of 8 and >= 128 each side.

    Returns the padded tensor and the pads (left, right, top, bottom) in pixels.
    """
    height, width = images.shape[-2:]
    pad_h = max(_MIN_SIZE, -(-height // _MULTIPLE) * _MULTIPLE) - height
    pad_w = max(_MIN_SIZE, -(-width // _MULTIPLE) * _MULTIPLE) - width
    pads = (pad_w // 2, pad_w - pad_w // 2, pad_h // 2, pad_h - pad_h // 2)
    return F.pad(images, pads, mode='replicate'), pads


def unpad(tensor: torch.Tensor, pads: tuple[int, int, int, int]) -> torch.Tensor:
    """(B, C, H + top + bottom, W + left + right) tensor cropped back to (B, C, H, W)."""
    left, right, top, bottom = pads
    height, width = tensor.shape[-2:]
    return tensor[..., top:height - bottom, left:width - right]


class RaftFlow(FlowBackend):
    """torchvision RAFT; subclasses fix the variant ('large' or 'small').

    Keyword options:
        checkpoint: path of a weights file, original princeton-vl layout (keys 'module.fnet...')
            or torchvision's state dict; or None.
        weights: name of torchvision's pretrained weights ('C_T_V2', 'DEFAULT', ... see
            `raft_weights.named_weights`), read from the torch cache or downloaded; or None.
            At most one of checkpoint / weights; neither = random weights (tests only).
        download: whether named weights missing from the torch cache may be downloaded.
        iterations: recurrent refinement steps, >= 1. Default 12, the number torchvision
            and the paper evaluate with; fewer is faster and coarser.
        device: 'auto' | 'cpu' | 'cuda' | 'cuda:N' (see `resolve_device`).
        precision: 'fp32', or 'fp16' / 'bf16' autocast (CUDA only).
    """

    variant = ''

    def __init__(self, *, checkpoint: str | os.PathLike | None = _D['checkpoint'],
                 weights: str | None = _D['weights'], download: bool = _D['download'],
                 iterations: int = _D['iterations'], device: str = _D['device'],
                 precision: str = _D['precision']):
        if checkpoint is not None and weights is not None:
            raise ValueError(f'give checkpoint or weights, not both: got checkpoint={checkpoint!r}'
                             f', weights={weights!r}')
        self.iterations = check_option('iterations', iterations, int, 1)
        self.device = resolve_device(device)
        if precision not in PRECISIONS:
            raise ValueError(f'precision must be one of {tuple(PRECISIONS)}, got {precision!r}')
        if precision != 'fp32' and self.device == 'cpu':
            raise ValueError(f"precision {precision!r} needs a CUDA device, but device {device!r}"
                             " is the CPU; use precision 'fp32' on the CPU")
        self.precision = precision
        self._model = raft_weights.build_model(self.variant)
        self.weights_source = self._load(checkpoint, weights, check_option(
            'download', download, bool, False))
        self.random_init = self.weights_source is None
        self._model.eval().requires_grad_(False).to(self.device)

    @property
    def model(self) -> torch.nn.Module:
        """The torchvision RAFT module, weights loaded, in eval mode on `device`.

        For callers that run the network themselves (the device path,
        `sphstereo_ros.device.pipeline`); it must not be trained or moved.
        """
        return self._model

    def _load(self, checkpoint, weights, download: bool) -> str | None:
        """Load the chosen weights into the model; return where they came from (None: random)."""
        if checkpoint is not None:
            state = raft_weights.read_checkpoint(checkpoint, self.variant)
            source = str(checkpoint)
        elif weights is not None:
            state = raft_weights.read_named(self.variant, weights, download=download)
            source = f'torchvision {raft_weights.named_weights(self.variant, weights)}'
        else:
            _LOG.warning('%s has random weights: its flow is meaningless (shape tests only)',
                         self.name)
            return None
        self._model.load_state_dict(state, strict=True)
        return source

    def flow_torch(self, images0: torch.Tensor, images1: torch.Tensor) -> torch.Tensor:
        """Flow from images0 to images1 on tensors already on `device`.

        Args:
            images0, images1: float tensors (B, 3, H, W), RGB values in [0, 255], on `device`.

        Returns:
            float32 (B, 2, H, W) on `device`: (u1 - u0, v1 - v0) in pixels.
        """
        for name, images in (('images0', images0), ('images1', images1)):
            if not (isinstance(images, torch.Tensor) and images.ndim == 4
                    and images.shape[1] == 3 and images.is_floating_point()):
                raise ValueError(f'{name} must be a float tensor (B, 3, H, W), got '
                                 f'{getattr(images, "dtype", type(images).__name__)} '
                                 f'{tuple(getattr(images, "shape", ()))}')
            if images.device != torch.device(self.device):
                raise ValueError(f'{name} must be on {self.device}, got {images.device}')
        if images0.shape != images1.shape:
            raise ValueError(f'images1 must have the shape of images0 {tuple(images0.shape)}, '
                             f'got {tuple(images1.shape)}')
        return self._run(images0, images1)

    def _run(self, images0: torch.Tensor, images1: torch.Tensor) -> torch.Tensor:
        """flow_torch without the checks."""
        # Both images of a pair share the pads; they are stacked so one F.pad serves both.
        padded, pads = pad_to_multiple(torch.cat([images0, images1]) * (2.0 / 255.0) - 1.0)
        padded0, padded1 = padded.chunk(2)
        autocast = (torch.autocast('cuda', dtype=PRECISIONS[self.precision])
                    if self.precision != 'fp32' else contextlib.nullcontext())
        # no_grad rather than inference_mode: callers may edit the returned flow in place.
        with torch.no_grad(), autocast:
            flow = self._model(padded0, padded1, num_flow_updates=self.iterations)[-1]
        return unpad(flow, pads).float()

    def _flow(self, image0: np.ndarray, image1: np.ndarray) -> np.ndarray:
        flows = self._run(self._to_tensor(image0), self._to_tensor(image1))
        return _to_numpy(flows[0])

    def forward_backward(self, image0: np.ndarray, image1: np.ndarray, *,
                         start=None) -> tuple[np.ndarray, np.ndarray]:
        """Flow image0 -> image1 and image1 -> image0 in one batched pass of the network.
        ``start`` is ignored: torchvision's RAFT takes no initial flow (docs/accuracy.md,
        "Near range")."""
        check_image_pair(image0, image1)
        tensor0, tensor1 = self._to_tensor(image0), self._to_tensor(image1)
        flows = self._run(torch.cat([tensor0, tensor1]), torch.cat([tensor1, tensor0]))
        return _to_numpy(flows[0]), _to_numpy(flows[1])

    def _to_tensor(self, image: np.ndarray) -> torch.Tensor:
        """float32 (1, 3, H, W) on `device` of a uint8 (H, W) or (H, W, 3) image.

        Grey images are replicated to 3 channels, as the network was trained on RGB.
        """
        # torch warns on read-only arrays (e.g. views of message buffers): copy those.
        array = np.ascontiguousarray(image) if image.flags.writeable else image.copy()
        tensor = torch.from_numpy(array).to(self.device)
        tensor = tensor[..., None].expand(*tensor.shape, 3) if tensor.ndim == 2 else tensor
        return tensor.permute(2, 0, 1)[None].float()


def _to_numpy(flow: torch.Tensor) -> np.ndarray:
    """float32 (H, W, 2) numpy array of a (2, H, W) flow tensor."""
    return np.ascontiguousarray(flow.permute(1, 2, 0).cpu().numpy(), dtype=np.float32)


class RaftLargeFlow(RaftFlow):
    """RAFT large (5.3 M parameters); options as `RaftFlow`."""

    name = 'raft_large'
    variant = 'large'


class RaftSmallFlow(RaftFlow):
    """RAFT small (1.0 M parameters); options as `RaftFlow`."""

    name = 'raft_small'
    variant = 'small'


def plain_raft_flows(model: torch.nn.Module, erp0: np.ndarray, erp1: np.ndarray, *, device,
                     iterations: int, backward: bool) -> list[np.ndarray]:
    """The flows of an RGB uint8 pair as a plain torchvision RAFT call computes them: fresh
    fp32 tensors uploaded per image, ``iterations`` updates, the last prediction; the
    forward flow, and with ``backward`` the flow from ``erp1`` back to ``erp0`` too (each
    ``(H, W, 2)`` float32). The published recipe that ``sphstereo bench --baseline``
    compares the pipeline with (sphstereo_ros.benchmarking.paths)."""
    tensors = [torch.from_numpy(erp).to(device).permute(2, 0, 1)[None].float()
               for erp in (erp0, erp1)]
    padded = [pad_to_multiple(t * (2.0 / 255.0) - 1.0) for t in tensors]
    pads = padded[0][1]
    with torch.no_grad():
        flows = [unpad(model(padded[0][0], padded[1][0], num_flow_updates=iterations)[-1],
                       pads)]
        if backward:
            flows.append(unpad(model(padded[1][0], padded[0][0],
                                     num_flow_updates=iterations)[-1], pads))
    return [f[0].permute(1, 2, 0).cpu().numpy() for f in flows]
