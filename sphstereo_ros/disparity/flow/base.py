"""The interface every optical-flow backend offers, and the registry that builds one by name.

A backend turns a pair of images into dense flow from the first image to the second,
``flow = (u1 - u0, v1 - v0)`` in pixels (docs/conventions.md, "Disparity and range"). It knows
nothing of rigs or ROS. Adding a backend means writing one module with a `FlowBackend`
subclass and adding its record to `sphstereo_ros.schema.BACKENDS`, with its
``flow.<family>.*`` option rows (docs/code.md, "Adding a flow backend").
"""
from __future__ import annotations

import abc
import importlib
import inspect

import cv2
import numpy as np

from ... import schema
from ...config import FlowConfig, check_option
from ...params import ConfigError

__all__ = ['FlowBackend', 'available_backends', 'backend_class', 'backend_from_config',
           'backend_options', 'check_image_pair', 'check_option', 'gradient_energy',
           'make_backend', 'texture_energy', 'to_gray']

def check_image_pair(image0, image1) -> None:
    """Raise ValueError unless image0 and image1 are uint8 arrays of one shape (H, W) or (H, W, 3).

    Colour images are RGB. Both must be non-empty.
    """
    for name, image in (('image0', image0), ('image1', image1)):
        if not isinstance(image, np.ndarray):
            raise ValueError(f'{name} must be a numpy.ndarray, got {type(image).__name__}')
        if image.dtype != np.uint8:
            raise ValueError(f'{name} must have dtype uint8, got {image.dtype}')
        if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
            raise ValueError(f'{name} must have shape (H, W) or (H, W, 3), got {image.shape}')
        if image.shape[0] == 0 or image.shape[1] == 0:
            raise ValueError(f'{name} must be non-empty, got shape {image.shape}')
    if image0.shape != image1.shape:
        raise ValueError(f'image1 must have the shape of image0 {image0.shape}, '
                         f'got {image1.shape}')


#: Where :func:`texture_energy` is above this, an image has texture enough to measure
#: flow in both directions (a blinded camera, a blank wall have less).
TEXTURE_ENERGY = 50.0


def gradient_energy(grey: np.ndarray, *, dx: int, dy: int, window: int = 9) -> np.ndarray:
    """float32 (H, W) mean over ``window`` x ``window`` pixels of the squared Sobel
    derivative (``dx``, ``dy``: 1 along that axis, 0 not) of uint8 ``grey``, grey
    levels^2 per pixel^2: where it is small the image has no texture to match."""
    gradient = cv2.Sobel(grey, cv2.CV_32F, dx, dy, ksize=3)
    return cv2.boxFilter(gradient * gradient, -1, (window, window))


def texture_energy(grey: np.ndarray, *, window: int = 9) -> np.ndarray:
    """:func:`gradient_energy` along both axes, added (grey levels^2 per pixel^2)."""
    return gradient_energy(grey, dx=1, dy=0, window=window) + \
        gradient_energy(grey, dx=0, dy=1, window=window)


def to_gray(image: np.ndarray) -> np.ndarray:
    """uint8 (H, W) grey of a uint8 (H, W) or (H, W, 3) RGB image, C-contiguous for OpenCV."""
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(image)


class FlowBackend(abc.ABC):
    """Dense optical flow between two images of the same shape.

    Attributes:
        name: the registry name of the backend ('dis', 'raft_small', ...).
        device: where it computes: 'cpu' or 'cuda:N'.
        uses_axis: True if the backend needs the disparity axis hint (see `make_backend`).
        takes_start: True if `forward_backward` can start from a given flow (DIS with
            ``seed: search``).
    """

    name: str = ''
    device: str = 'cpu'
    uses_axis: bool = False
    takes_start: bool = False

    def __call__(self, image0: np.ndarray, image1: np.ndarray) -> np.ndarray:
        """Flow from image0 to image1.

        Args:
            image0, image1: uint8 arrays, both (H, W) or both (H, W, 3) RGB.

        Returns:
            float32 (H, W, 2): (u1 - u0, v1 - v0) in pixels for each pixel of image0;
            NaN where the backend found no match.
        """
        check_image_pair(image0, image1)
        return self._flow(image0, image1)

    def backward(self, image0: np.ndarray, image1: np.ndarray) -> np.ndarray:
        """Flow from image1 back to image0, for a forward-backward consistency check.

        Same arguments as `__call__`; returns float32 (H, W, 2), (u0 - u1, v0 - v1) in pixels
        for each pixel of image1.
        """
        check_image_pair(image0, image1)
        return self._backward(image0, image1)

    def forward_backward(self, image0: np.ndarray, image1: np.ndarray, *,
                         start=None) -> tuple[np.ndarray, np.ndarray]:
        """Both `__call__(image0, image1)` and `backward(image0, image1)`, as a tuple.

        Args:
            start: optional pair of ``(H, W, 2)`` float32 flows, forward and backward,
                to start from (the full-range search's answer,
                :class:`~sphstereo_ros.disparity.search.SearchResult`); a backend that
                takes a start (``takes_start``) begins its own search there, the others
                ignore it.

        Backends that can do both in one pass (a batch of two on a GPU) override this.
        """
        check_image_pair(image0, image1)
        if start is not None and self.takes_start:
            return self._flow_from(image0, image1, start[0]), \
                self._backward_from(image0, image1, start[1])
        return self._flow(image0, image1), self._backward(image0, image1)

    def _flow_from(self, image0: np.ndarray, image1: np.ndarray,
                   start: np.ndarray) -> np.ndarray:
        """The forward flow started from ``start`` (backends with ``takes_start``)."""
        raise NotImplementedError(f'{type(self).__name__} takes no start')

    def _backward_from(self, image0: np.ndarray, image1: np.ndarray,
                       start: np.ndarray) -> np.ndarray:
        """The backward flow started from ``start`` (backends with ``takes_start``)."""
        raise NotImplementedError(f'{type(self).__name__} takes no start')

    def check_size(self, height: int, width: int) -> None:
        """Raise ValueError if the backend cannot compute flow on images of this size.

        The pipeline calls it once with its ERP size, so that a setting the size rules
        out stops at start-up rather than at the first frame. Backends without limits
        keep this default, which accepts every size.
        """

    @abc.abstractmethod
    def _flow(self, image0: np.ndarray, image1: np.ndarray) -> np.ndarray:
        """Flow from image0 to image1 on already validated inputs (see `__call__`)."""

    def _backward(self, image0: np.ndarray, image1: np.ndarray) -> np.ndarray:
        # Flow is symmetric in its arguments for most backends; a matcher with a one-sided
        # search range (sgbm) overrides this.
        return self._flow(image1, image0)

    def __repr__(self) -> str:
        return f'{type(self).__name__}(name={self.name!r}, device={self.device!r})'


def available_backends() -> tuple[str, ...]:
    """Names accepted by `make_backend`, sorted: those of `schema.BACKENDS`, the
    ``flow.backend`` choices."""
    return tuple(sorted(schema.BACKENDS))

def backend_class(name: str) -> type[FlowBackend]:
    """The `FlowBackend` subclass of the record ``name`` in `schema.BACKENDS` (its module
    imported now); ValueError for an unknown name."""
    record = schema.backend(name)
    if record is None:
        raise ValueError(f'flow backend must be one of {available_backends()}, got {name!r}')
    module_name, class_name = record.target.split(':')
    module = importlib.import_module(module_name, package=__package__)
    return getattr(module, class_name)


def backend_options(name: str) -> tuple[str, ...]:
    """The keyword options the backend registered under name accepts."""
    parameters = inspect.signature(backend_class(name).__init__).parameters
    return tuple(p.name for p in parameters.values() if p.kind is inspect.Parameter.KEYWORD_ONLY)


def make_backend(name: str, *, axis: int | None = None, **options) -> FlowBackend:
    """Build the flow backend registered under name.

    Args:
        name: one of `available_backends()`.
        axis: disparity axis hint: 0 = disparity along u (rows are epipolar lines, the
            left_right rig), 1 = along v (columns, the top_bottom rig). Passed on only to
            backends that use it (`uses_axis`); the others ignore it. None = backend default.
        **options: keyword options of that backend (see `backend_options(name)`).

    Raises:
        ValueError: unknown name, bad axis, or an option the backend does not accept.
    """
    cls = backend_class(name)
    if axis not in (None, 0, 1):
        raise ValueError(f'axis must be 0, 1 or None, got {axis!r}')
    allowed = backend_options(name)
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f'flow backend {name!r} accepts options {allowed}, got unknown {unknown}')
    if cls.uses_axis and axis is not None:
        options = {**options, 'axis': axis}
    return cls(**options)


def backend_from_config(flow: FlowConfig, *, axis: int | None = None,
                        **overrides) -> FlowBackend:
    """The backend ``flow.backend`` with the options of its family
    (``flow.<family>``); ``overrides`` win over them.

    Raises:
        ConfigError: ``flow.backend 'NAME': `` and what the backend refused.
    """
    try:
        return make_backend(flow.backend, axis=axis, **{**flow.options(), **overrides})
    except ValueError as exc:
        raise ConfigError(f'flow.backend {flow.backend!r}: {exc}') from None
