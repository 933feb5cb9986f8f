"""The record of one camera model: everything the package derives from a model.

A model is one :class:`CameraModel` beside its formulas (the fisheye models in
:mod:`~sphstereo_ros.geometry.fisheye`, the 360 camera in
:mod:`~sphstereo_ros.geometry.camera_models`); :data:`camera_models.MODELS` lists them,
and from that come the allowed values of ``camN.model``, the number of intrinsics and
distortion terms a camera must give, their checks, the schema's description of the
terms and the models table of docs/conventions.md (docs/code.md, "Adding a camera model").
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable


def no_check(distortion: tuple) -> None:
    """The check of a model that takes any finite distortion terms."""


@dataclass(frozen=True)
class CameraModel:
    """One camera model.

    Attributes:
        name: the ``camN.model`` value.
        intrinsics: the names of its intrinsics, in order (``('fx', 'fy', 'cx', 'cy')``,
            pixels), or ``()``.
        distortion: the names of its distortion terms, in order, or ``()``.
        project: ``(points_in_camera (..., 3), params) -> (pixels (..., 2), valid (...))``;
            the caller adds the field-of-view and image-bounds checks.
        unproject: ``(pixels (..., 2), params) -> (unit_rays (..., 3), valid (...))``; the
            caller adds the same checks.
        equivalent: one line for the docs: the same model elsewhere, or what it is.
        check: ``(distortion terms) -> None``, ``ValueError`` for terms the model cannot
            use (their number and finiteness are checked before).
        panorama: the image holds the whole sphere: no field of view limits it and its
            columns wrap across the seam (remapping uses ``BORDER_WRAP``).
        max_fov_deg: the field of view ``fov_deg`` must stay below (a pinhole model:
            180); 360: any up to the whole sphere.
    """

    name: str
    intrinsics: tuple
    distortion: tuple
    project: Callable
    unproject: Callable
    equivalent: str
    check: Callable = no_check
    panorama: bool = False
    max_fov_deg: float = 360.0
