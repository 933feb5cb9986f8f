"""Exact ground truth on cam0's ERP grid, from the scene geometry (not images).

For every ERP pixel of cam0 (docs/conventions.md, "ERP grid" and "Disparity and range"):

- the rect ray d_rect of the pixel centre is turned into cam0 (= world) by
  R_rect0^T and traced from the origin: range r0 and scene point P;
- cam1 sees P along ray_rect1 = R_rect0 @ (P - c1) (R_rect1 = R_rect0 R^T),
  so alpha1 = alpha(ray_rect1) and disparity = (alpha0 - alpha1) * f_alpha;
- the sky (no hit) has range inf and disparity 0, and cam1 looks at it along
  the same direction;
- in_fov: both lenses see P (camera_models.project valid in each frame);
- occluded: the ray from c1 towards P meets a surface before P.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.camera_models import project
from .tracer import Scene, trace

# A surface nearer to c1 than (1 - OCCLUSION_EPS) * |P - c1| hides P from cam1.
OCCLUSION_EPS = 1e-6


@dataclass(frozen=True)
class GroundTruth:
    """Ground truth of one frame; every array is (H, W) on the rig's ERP grid.

    disparity: float64 ERP pixels, 0 for sky, NaN outside `in_fov`.
    range: float64 metres from cam0 along the pixel's ray, inf for sky, NaN
        outside `in_fov`.
    in_fov: bool, both cameras' lenses see the point (or the sky direction).
    occluded: bool, cam1's line of sight to the point is blocked (its
        disparity is still the geometric one, as KITTI's 'disp_occ').
    sky: bool, the ray hits nothing (range inf, disparity 0).
    """

    disparity: np.ndarray
    range: np.ndarray
    in_fov: np.ndarray
    occluded: np.ndarray
    sky: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool: in both fields of view, not occluded, not sky."""
        return self.in_fov & ~self.occluded & ~self.sky


def _in_both_fields(rig, points: np.ndarray, sky: np.ndarray) -> np.ndarray:
    """(H, W) bool: cam0 and cam1 see world points (H, W, 3).

    Where `sky` (H, W) is True the point is a direction at infinity, which
    cam1 sees rotated but not translated (X1 = R X0 + t loses t there).
    """
    _, valid0 = project(points, rig.cam0)
    translation = np.where(sky[..., None], 0.0, np.asarray(rig.translation, dtype=np.float64))
    _, valid1 = project(points @ rig.rotation.T + translation, rig.cam1)
    return valid0 & valid1


def _rows(scene: Scene, rig, rays_in_rect: np.ndarray, alpha0: np.ndarray):
    """Ground truth of a block of ERP rows: rays (h, W, 3), alpha0 (h, W) radians.

    Returns (disparity, range, in_fov, occluded, sky), each (h, W), unmasked.
    """
    # rays_in_cam0 = R_rect0^T @ rays_in_rect, written for row vectors.
    rays_in_cam0 = rays_in_rect @ rig.R_rect0
    hit0 = trace(scene, np.zeros(3), rays_in_cam0)
    sky = hit0.primitive < 0
    c1 = np.asarray(rig.cam1_centre, dtype=np.float64)
    to_point = np.where(sky[..., None], rays_in_cam0, hit0.point - c1)
    distance1 = np.where(sky, np.inf, np.linalg.norm(to_point, axis=-1))
    alpha1, _ = rig.erp.angles_of_rays(to_point @ rig.R_rect0.T)
    disparity = np.where(sky, 0.0, (alpha0 - alpha1) * rig.erp.f_alpha)
    occluded = trace(scene, c1, to_point).distance < distance1 * (1.0 - OCCLUSION_EPS)
    in_fov = _in_both_fields(rig, np.where(sky[..., None], rays_in_cam0, hit0.point), sky)
    return disparity, hit0.distance, in_fov, occluded, sky


def compute_ground_truth(scene: Scene, rig) -> GroundTruth:
    """Disparity, range and masks of `scene` seen by `rig` on `rig.erp` (float64).

    Works through blocks of ERP rows so that memory stays bounded for large grids.
    """
    grid = rig.erp
    alpha0, _ = grid.angle_maps()
    rays_in_rect = grid.rays_in_rect()
    shape = (grid.height, grid.width)
    out = [np.empty(shape), np.empty(shape), np.empty(shape, bool), np.empty(shape, bool),
           np.empty(shape, bool)]
    block = max(1, (1 << 18) // grid.width)
    for start in range(0, grid.height, block):
        rows = slice(start, start + block)
        for array, values in zip(out, _rows(scene, rig, rays_in_rect[rows], alpha0[rows])):
            array[rows] = values
    disparity, distance, in_fov, occluded, sky = out
    return GroundTruth(disparity=np.where(in_fov, disparity, np.nan),
                       range=np.where(in_fov, distance, np.nan),
                       in_fov=in_fov, occluded=occluded & in_fov, sky=sky & in_fov)
