"""The relative rotation of cam1 from the orthogonal flow channel (docs/calibration.md).

On a correctly calibrated rig a match stays on its epipolar plane: in the rect frame the
flow from the cam0 ERP image to the cam1 ERP image has no component across the baseline
axis. A small error in cam1's rotation turns every cam1 ray by the same rotation
``phi`` (rect frame), which moves the matched point across the epipolar planes by
``dbeta = grad(beta) . (phi x d1)``: for ``left_right``
``dbeta = -phi_x + tan(alpha) (phi_y sin(beta) + phi_z cos(beta))`` (the derivation is
in docs/calibration.md). This module fits ``phi``
to the measured orthogonal flow, robustly, with the correspondences held fixed
(:func:`estimate_rotation`), and turns it into a corrected rig (:func:`corrected_rig`).
Pure numpy on arrays; no image work.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..geometry.erp import ErpGrid
from ..geometry.rig import Rig

#: Pixels nearer than this to a pole of the baseline axis (degrees of alpha) are left
#: out: there the epipolar planes meet and the angle across them is ill-defined.
MAX_ALPHA_DEG = 80.0
#: The scale of the robust (Cauchy) weights, in units of the residuals' spread (MAD).
CAUCHY_SCALE = 2.385


def rotation_exp(vector) -> np.ndarray:
    """``(3, 3)`` rotation of the rotation vector ``vector`` (axis times angle, radians)."""
    v = np.asarray(vector, float)
    angle = float(np.linalg.norm(v))
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    if angle < 1e-12:
        return np.eye(3) + k
    k /= angle
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def rotation_log(rotation) -> np.ndarray:
    """The rotation vector of a ``(3, 3)`` rotation (angles below 180 degrees)."""
    m = np.asarray(rotation, float)
    cosine = max(-1.0, min(1.0, (np.trace(m) - 1.0) / 2.0))
    angle = math.acos(cosine)
    axis = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    if angle < 1e-9:
        return axis / 2.0
    return axis * (angle / (2.0 * math.sin(angle)))


@dataclass(frozen=True)
class Correspondences:
    """Matched rays of valid pixels: ``beta0`` (radians) of the cam0 pixel and ``rays1``
    ``(N, 3)``, the rect-frame ray of the point the flow reached in the cam1 ERP image."""

    beta0: np.ndarray
    rays1: np.ndarray

    def __len__(self) -> int:
        return len(self.beta0)

    @staticmethod
    def concatenate(parts) -> 'Correspondences':
        parts = list(parts)
        return Correspondences(beta0=np.concatenate([p.beta0 for p in parts]),
                               rays1=np.concatenate([p.rays1 for p in parts]))


def correspondences(flow: np.ndarray, valid: np.ndarray, grid: ErpGrid, *,
                    max_alpha_deg: float = MAX_ALPHA_DEG, step: int = 1) -> Correspondences:
    """The matches of one frame: ``flow`` ``(H, W, 2)`` from the cam0 to the cam1 ERP
    image, ``valid`` ``(H, W)`` the pixels to use (EACS's, so without the ones the
    consistency check rejects); every ``step``-th pixel in both directions."""
    h, w = valid.shape
    rows, cols = np.mgrid[0:h:step, 0:w:step]
    flow = np.asarray(flow)[rows, cols]
    keep = np.asarray(valid)[rows, cols] & np.all(np.isfinite(flow), axis=-1)
    u0, v0 = cols[keep].astype(float), rows[keep].astype(float)
    u1, v1 = u0 + flow[keep][:, 0], v0 + flow[keep][:, 1]
    alpha0, beta0 = angles_of_pixels(grid, u0, v0)
    alpha1, beta1 = angles_of_pixels(grid, u1, v1)
    limit = math.radians(max_alpha_deg)
    near = (np.abs(alpha0) < limit) & (np.abs(alpha1) < limit)
    return Correspondences(beta0=beta0[near],
                           rays1=grid.rays_of_angles(alpha1[near], beta1[near]))


def matches_of(disparity: np.ndarray, orthogonal: np.ndarray, grid: ErpGrid, *,
               max_alpha_deg: float = MAX_ALPHA_DEG, step: int = 1) -> Correspondences:
    """:func:`correspondences` of a pipeline result: its disparity (the flow along the
    axis is ``-d``) and its orthogonal flow, both NaN where invalid."""
    disparity = np.asarray(disparity, np.float32)
    orthogonal = np.asarray(orthogonal, np.float32)
    valid = np.isfinite(disparity) & np.isfinite(orthogonal)
    along = np.where(valid, -disparity, 0.0)
    across = np.where(valid, orthogonal, 0.0)
    flow = np.stack([along, across] if grid.disparity_axis == 0 else [across, along], axis=-1)
    return correspondences(flow, valid, grid, max_alpha_deg=max_alpha_deg, step=step)


def angles_of_pixels(grid: ErpGrid, u, v):
    """``(alpha, beta)`` radians of continuous pixel coordinates (the inverse of
    ``ErpGrid.pixels_of_angles``)."""
    ia, ib = (u, v) if grid.disparity_axis == 0 else (v, u)
    alpha = grid.alpha_range[0] + (np.asarray(ia, float) + 0.5) * grid.delta_alpha
    beta = grid.beta_range[0] + (np.asarray(ib, float) + 0.5) * grid.delta_beta
    return alpha, beta


def _beta_and_gradient(rays: np.ndarray, axis: int):
    """``beta`` of rect rays and its gradient with respect to the ray."""
    x, y, z = rays[:, 0], rays[:, 1], rays[:, 2]
    across = y if axis == 0 else x  # beta = atan2(y, z) (left_right), atan2(x, z)
    norm = across * across + z * z
    gradient = np.zeros_like(rays)
    gradient[:, 1 if axis == 0 else 0] = z / norm
    gradient[:, 2] = -across / norm
    return np.arctan2(across, z), gradient


def residuals(matches: Correspondences, phi, grid: ErpGrid):
    """``(residual, jacobian)``: the angle across the epipolar planes (radians) of every
    match once cam1's rays are turned by ``phi``, and its derivative ``(N, 3)`` with
    respect to a further turn."""
    turned = matches.rays1 @ rotation_exp(phi).T
    beta, gradient = _beta_and_gradient(turned, grid.disparity_axis)
    residual = np.angle(np.exp(1j * (beta - matches.beta0)))  # wrapped to (-pi, pi]
    # d(R d)/d(dphi) for a turn on the left is -[R d]x: row i of the jacobian is
    # gradient . (e_k x turned) = (turned x gradient)_k
    jacobian = np.cross(turned, gradient)
    return residual, jacobian


@dataclass(frozen=True)
class RotationEstimate:
    """The fitted turn ``phi`` of cam1's rays (rect frame, radians) and its figures.

    ``covariance`` (rad^2) is the fit's; ``residual_before_px`` / ``residual_after_px``
    the median ``|orthogonal flow|`` of the used matches, pixels across the baseline
    axis, with no turn and with ``phi``; ``matches`` how many were used and
    ``inliers`` how many carry weight (within a few spreads of the fit).
    """

    phi: np.ndarray
    covariance: np.ndarray
    residual_before_px: float
    residual_after_px: float
    matches: int
    inliers: int

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))


class TooFewMatches(ValueError):
    """Not enough valid matches (or not enough spread of them) to fit a rotation."""


def estimate_rotation(matches: Correspondences, grid: ErpGrid, *, start=(0.0, 0.0, 0.0),
                      iterations: int = 10, min_matches: int = 200) -> RotationEstimate:
    """Robust Gauss-Newton (iteratively reweighted, Cauchy weights) for the turn ``phi``
    of cam1's rays that brings every match back onto its epipolar plane.

    Raises:
        TooFewMatches: fewer than ``min_matches`` matches, or a singular fit.
    """
    if len(matches) < min_matches:
        raise TooFewMatches(f'{len(matches)} valid matches away from the poles; at least '
                            f'{min_matches} are needed to fit a rotation')
    pitch = grid.delta_beta  # radians per pixel across the baseline axis
    phi = np.asarray(start, float).copy()
    before, _ = residuals(matches, np.zeros(3), grid)
    weights = np.ones(len(matches))
    for _ in range(iterations):
        residual, jacobian = residuals(matches, phi, grid)
        spread = 1.4826 * np.median(np.abs(residual - np.median(residual))) + 1e-3 * pitch
        weights = 1.0 / (1.0 + (residual / (CAUCHY_SCALE * spread)) ** 2)
        normal = (jacobian * weights[:, None]).T @ jacobian
        if np.linalg.cond(normal) > 1e12:
            raise TooFewMatches('the valid matches do not constrain all three axes of the '
                                'rotation (too little of the grid is matched)')
        step = -np.linalg.solve(normal, (jacobian * weights[:, None]).T @ residual)
        phi = rotation_log(rotation_exp(step) @ rotation_exp(phi))
        if np.linalg.norm(step) < 1e-9:
            break
    residual, jacobian = residuals(matches, phi, grid)
    normal = (jacobian * weights[:, None]).T @ jacobian
    dof = max(1.0, weights.sum() - 3.0)
    variance = float((weights * residual ** 2).sum() / dof)
    return RotationEstimate(
        phi=phi, covariance=variance * np.linalg.inv(normal),
        residual_before_px=float(np.median(np.abs(before)) / pitch),
        residual_after_px=float(np.median(np.abs(residual)) / pitch),
        matches=len(matches), inliers=int((weights > 0.5).sum()))


def corrected_rig(rig: Rig, phi) -> Rig:
    """``rig`` with cam1's rotation corrected by the turn ``phi`` of its rays (rect
    frame): ``R_rect1`` becomes ``Exp(phi) R_rect1``; cam1's centre (and so the baseline
    and the rect frame) is unchanged."""
    r_rect0 = rig.R_rect0
    r_rect1 = r_rect0 @ rig.rotation.T
    return _with_rotation(rig, (rotation_exp(phi) @ r_rect1).T @ r_rect0)


def _with_rotation(rig: Rig, rotation: np.ndarray) -> Rig:
    """``rig`` with cam1's rotation ``rotation`` and its centre where it was."""
    centre = -rig.rotation.T @ rig.translation
    return dataclasses.replace(rig, rotation=rotation, translation=-rotation @ centre)


def correction_in_cam1(rig: Rig, phi, covariance=None):
    """The correction as a rotation vector in cam1's frame, radians (``R_new = Exp(psi)
    R_old``), and its covariance: what ``sphstereo calibrate`` prints in degrees about
    cam1's x, y and z axes."""
    r_rect1 = rig.R_rect0 @ rig.rotation.T
    psi = -r_rect1.T @ np.asarray(phi, float)
    cov = None if covariance is None else r_rect1.T @ covariance @ r_rect1
    return psi, cov


def turn_cam1(rig: Rig, degrees) -> Rig:
    """``rig`` with cam1's rotation turned by ``degrees`` about cam1's x, y and z axes
    (``R' = Exp(psi) R``), cam1's centre kept: a rig whose calibration is that far off."""
    return _with_rotation(rig, rotation_exp(np.radians(np.asarray(degrees, float)))
                          @ rig.rotation)


def rotation_error_deg(rig: Rig, truth: Rig) -> float:
    """The angle between cam1's rotation in ``rig`` and in ``truth``, degrees."""
    return math.degrees(float(np.linalg.norm(rotation_log(rig.rotation @ truth.rotation.T))))
