"""Refine a rig's relative rotation from image pairs: rectify with the current rig, match,
fit the turn of cam1's rays that removes the orthogonal flow, rebuild the maps with the
corrected rotation, and again until the update is negligible (docs/calibration.md).

Also the online form (:class:`OnlineCalibration`): the same fit accumulated frame by
frame from the pipeline's own results, for ``calibration.online`` of disparity_node.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..config import EacsConfig
from ..disparity.flow.base import TEXTURE_ENERGY, texture_energy, to_gray
from ..disparity.pipeline import StereoPipeline, measures_orthogonal
from ..geometry.rig import Rig
from .rotation import (Correspondences, RotationEstimate, TooFewMatches, correction_in_cam1,
                       corrected_rig, estimate_rotation, matches_of, rotation_log)

#: Stop iterating when an update turns cam1 by less than this (degrees).
TOLERANCE_DEG = 5e-4
#: Every STEP-th pixel in both directions feeds the fit (neighbours are correlated).
STEP = 2
#: The forward-backward check the offline fit's matches pass, pixels: stricter than the
#: pipeline's default 3 px. Matches the check barely passes carry the matcher's bias
#: (measured on std512_top_bottom from the true rig: 0.014 degrees left at 3 px,
#: 0.006 at 1 px; docs/calibration.md).
CONSISTENCY_PX = 1.0
#: A frame needs this share of its valid pixels textured to say anything of the rotation
#: (a blinded camera, a blank wall).
MIN_TEXTURED_SHARE = 0.05
#: A frame whose textured matches all lie within this of zero disparity (95th
#: percentile), pixels, shows no parallax: cam1 frozen on cam0's view, or one image twice.
NO_PARALLAX_PX = 0.1


class Degenerate(TooFewMatches):
    """A frame (or pair) that says nothing of cam1's rotation: ``reason`` is ``'no
    texture'`` or ``'no parallax'``."""

    def __init__(self, reason: str, text: str):
        super().__init__(text)
        self.reason = reason


def frame_matches(result, grid, *, step: int) -> Correspondences:
    """The matches of one pipeline result that can be trusted for a fit: valid, away from
    the poles, and where cam0's ERP image (``result.erp0``) has texture (its
    :func:`~sphstereo_ros.disparity.flow.base.texture_energy` above ``TEXTURE_ENERGY``:
    on a uniform surface the matcher's flow is its prior, mostly zero, not a
    measurement).

    Raises:
        Degenerate: too few textured valid pixels, or no parallax between the cameras.
    """
    fault = getattr(result, 'fault', None)
    if fault is not None:  # the pipeline found the pair unmatchable: all invalid
        raise Degenerate('no parallax' if 'same image' in fault else 'no texture', fault)
    if result.orthogonal is None:
        raise Degenerate('no texture', 'no flow across the baseline in the result')
    # the matches EACS kept, before the confidence threshold: that says how sure a
    # range is, and would keep only the textured pixels of a weakly textured view
    matched = getattr(result, 'matched_disparity', None)
    matched = result.disparity if matched is None else matched
    valid = np.isfinite(matched) & np.isfinite(result.orthogonal)
    grey = to_gray(np.ascontiguousarray(result.erp0))
    textured = valid & (texture_energy(grey) > TEXTURE_ENERGY)
    if textured.sum() < MIN_TEXTURED_SHARE * max(1, valid.sum()) or not textured.any():
        raise Degenerate('no texture', f'{int(textured.sum())} of {int(valid.sum())} valid '
                         'pixels have texture: too little to measure a rotation (a blinded '
                         'camera, a blank view)')
    if np.percentile(np.abs(matched[textured]), 95) < NO_PARALLAX_PX:
        raise Degenerate('no parallax', 'no parallax between the cameras (every textured '
                         f'match within {NO_PARALLAX_PX} px of zero disparity): cam1 shows '
                         "cam0's view (a frozen or duplicated camera)")
    disparity = np.where(textured, matched, np.nan)
    return matches_of(disparity, result.orthogonal, grid, step=step)


def check_measures_orthogonal(backend) -> None:
    """``ValueError`` for a backend with no flow across the baseline (SGBM): it cannot see
    a rotation, and would report a perfect fit."""
    if not measures_orthogonal(backend):
        raise ValueError(f'flow backend {backend.name!r} measures no flow across the baseline '
                         "axis, so cam1's rotation cannot be refined with it; use dis or raft")


@dataclass(frozen=True)
class Calibration:
    """What :func:`calibrate` found.

    Attributes:
        rig: the refined rig (cam1's centre as given).
        correction_deg: ``R_new = Exp(psi) R_old``: ``psi`` in degrees about cam1's x, y
            and z axes.
        sigma_deg: its standard uncertainty per axis, degrees: the fit's, or with several
            frames the spread of the per-frame estimates when that is larger.
        residual_before_px, residual_after_px: median ``|orthogonal flow|`` over the
            matched pixels, with the given rig and with the refined one.
        iterations: fits made (each on maps rebuilt with the previous correction).
        matches: matched pixels in the last fit.
    """

    rig: Rig
    correction_deg: np.ndarray
    sigma_deg: np.ndarray
    residual_before_px: float
    residual_after_px: float
    iterations: int
    matches: int
    left_out: tuple = ()


def _frame_matches(pipeline: StereoPipeline, pairs, step: int) -> list:
    return [frame_matches(pipeline(image0, image1), pipeline.rig.erp, step=step)
            for image0, image1 in pairs]


def _usable(pipeline: StereoPipeline, pairs, step: int) -> tuple[list, list, tuple]:
    """``(pairs that say something, their matches with ``pipeline``, ((index, reason
    text), ...) of those left out)``."""
    usable, frames, left_out = [], [], []
    for index, pair in enumerate(pairs):
        try:
            frames.append(frame_matches(pipeline(*pair), pipeline.rig.erp, step=step))
        except Degenerate as exc:
            left_out.append((index, str(exc)))
            continue
        usable.append(pair)
    if not usable:
        raise TooFewMatches('every pair was left out: ' + '; '.join(
            f'pair {index + 1}: {text}' for index, text in left_out))
    return usable, frames, tuple(left_out)


def _spread(singles: list) -> np.ndarray:
    """The standard uncertainty of the mean of per-frame fits, per axis (radians); zeros
    with fewer than two."""
    if len(singles) < 2:
        return np.zeros(3)
    return np.std(np.array(singles), axis=0, ddof=1) / math.sqrt(len(singles))


def _fit(frames: list, grid, min_matches: int) -> tuple[RotationEstimate, np.ndarray]:
    """The fit of all frames together and the per-axis spread of per-frame fits."""
    estimate = estimate_rotation(Correspondences.concatenate(frames), grid,
                                 min_matches=min_matches)
    singles = []
    for matches in frames if len(frames) >= 2 else ():
        try:
            singles.append(estimate_rotation(matches, grid, min_matches=min_matches).phi)
        except TooFewMatches:
            pass
    return estimate, _spread(singles)


def calibrate(rig: Rig, pairs, *, backend, eacs: EacsConfig = EacsConfig(),
              max_iterations: int = 4, tolerance_deg: float = TOLERANCE_DEG,
              step: int = STEP, min_matches: int = 2000) -> Calibration:
    """Refine cam1's rotation of ``rig`` from ``pairs`` (uint8 fisheye images as the
    pipeline takes them), matched with ``backend`` and checked by ``eacs`` (its
    consistency check on, at :data:`CONSISTENCY_PX` at most).

    A pair with too little texture or no parallax (:func:`frame_matches`) is left out
    (``left_out`` says which and why); only textured matches feed the fit.

    Raises:
        ValueError: the rig's cameras share no ERP pixel, an image does not fit it, or
            the backend measures no flow across the baseline (SGBM).
        TooFewMatches: too few valid matches to fit (weak texture, wrong rig), or every
            pair left out.
    """
    pairs = list(pairs)
    if not pairs:
        raise ValueError('no image pair to calibrate from')
    check_measures_orthogonal(backend)
    eacs = dataclasses.replace(eacs, consistency_check=True,
                               consistency_px=min(eacs.consistency_px, CONSISTENCY_PX))
    pairs, frames, left_out = _usable(StereoPipeline(rig=rig, backend=backend, eacs=eacs),
                                      pairs, step)  # the first iteration's matches too
    current, before, iterations = rig, None, 0
    sigma = np.zeros(3)
    for iterations in range(1, max_iterations + 1):
        if iterations > 1:
            pipeline = StereoPipeline(rig=current, backend=backend, eacs=eacs)
            frames = _frame_matches(pipeline, pairs, step)
        estimate, spread = _fit(frames, current.erp, min_matches)
        if before is None:
            before = estimate.residual_before_px
        _, covariance = correction_in_cam1(current, estimate.phi, estimate.covariance)
        sigma = np.sqrt(np.diag(covariance) + spread ** 2)
        current = corrected_rig(current, estimate.phi)
        if math.degrees(float(np.linalg.norm(estimate.phi))) < tolerance_deg:
            break
    after = _frame_matches(StereoPipeline(rig=current, backend=backend, eacs=eacs), pairs,
                           step)
    final = estimate_rotation(Correspondences.concatenate(after), current.erp,
                              min_matches=min_matches)
    total = rotation_log(current.rotation @ rig.rotation.T)
    return Calibration(rig=current, correction_deg=np.degrees(total),
                       sigma_deg=np.degrees(sigma), residual_before_px=before,
                       residual_after_px=final.residual_before_px, iterations=iterations,
                       matches=final.matches, left_out=left_out)


@dataclass
class OnlineCalibration:
    """The fit accumulated over frames (disparity_node's ``calibration.online``).

    ``add`` keeps a thinned sample of a frame's matches (at most ``per_frame``) for the
    last ``frames`` frames, all measured with the same rig. ``estimate()`` fits them
    (warm-started from the previous fit, few iterations: it runs every few frames in the
    node's worker); the caller applies the correction once :meth:`confident` and starts
    again from the corrected rig (:meth:`reset`).
    """

    frames: int = 6
    per_frame: int = 2500
    min_matches: int = 1500
    #: The smallest correction applied (degrees); it must also exceed SIGMA_RATIO times
    #: its uncertainty.
    min_deg: float = 0.005
    sigma_ratio: float = 3.0
    iterations: int = 4
    #: The trust a correction needs (:meth:`distrust`): the orthogonal residual left
    #: after the fit at most this, pixels (a rotation explains a rig's orthogonal flow
    #: down to about 0.1 px; noise or unrelated images leave a pixel and more) ...
    max_residual_after_px: float = 0.5
    #: ... at least this share of the matches inliers of the robust fit ...
    min_inlier_share: float = 0.5
    #: ... and the frames' own fits agreeing: their spread (standard deviation, per
    #: axis) at most this share of the correction, or AGREEMENT_FLOOR_DEG.
    agreement: float = 0.5
    agreement_floor_deg: float = 0.05
    _matches: list = field(default_factory=list)
    _phi: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _singles_std: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))

    def reset(self) -> None:
        self._matches, self._phi, self._singles_std = [], np.zeros(3), np.zeros(3)

    def add(self, result, grid, step: int = 4) -> int:
        """Take one pipeline result's trusted matches (:func:`frame_matches`); returns how
        many were kept.

        Raises:
            Degenerate: the frame says nothing of the rotation (it is not held).
        """
        matches = frame_matches(result, grid, step=step)
        if len(matches) > self.per_frame:
            keep = self._rng.choice(len(matches), self.per_frame, replace=False)
            matches = Correspondences(beta0=matches.beta0[keep], rays1=matches.rays1[keep])
        self._matches = (self._matches + [matches])[-self.frames:]
        return len(matches)

    @property
    def frames_held(self) -> int:
        return len(self._matches)

    @property
    def full(self) -> bool:
        """True once ``frames`` frames are held: the window a decision is made on."""
        return self.frames_held >= self.frames

    def estimate(self, grid, *, with_spread: bool = False
                 ) -> tuple[RotationEstimate, np.ndarray] | None:
        """The fit over the frames held and (``with_spread``) the spread of per-frame
        fits, radians (else zeros); None when there are too few matches or frames."""
        if self.frames_held < 2 or sum(len(m) for m in self._matches) < self.min_matches:
            return None
        try:
            estimate = estimate_rotation(Correspondences.concatenate(self._matches), grid,
                                         start=self._phi, iterations=self.iterations,
                                         min_matches=self.min_matches)
            singles = [estimate_rotation(m, grid, start=estimate.phi, iterations=2,
                                         min_matches=min(200, len(m))).phi
                       for m in self._matches if len(m) >= 200] if with_spread else []
        except TooFewMatches:
            return None
        self._phi = estimate.phi
        self._singles_std = (np.std(np.array(singles), axis=0, ddof=1) if len(singles) >= 2
                             else np.zeros(3))
        return estimate, _spread(singles)

    def distrust(self, estimate: RotationEstimate) -> str | None:
        """Why the fit of a full window is not to be trusted, or None: too much orthogonal
        flow left after it, too few inliers, or frames whose own fits disagree (what
        noise, unrelated images and weak texture give)."""
        if estimate.residual_after_px > self.max_residual_after_px:
            return (f'{estimate.residual_after_px:.2f} px of orthogonal flow left after the '
                    f'fit (more than {self.max_residual_after_px:g}): not a rotation')
        if estimate.inliers < self.min_inlier_share * estimate.matches:
            return (f'{estimate.inliers} inliers of {estimate.matches} matches (fewer than '
                    f'{self.min_inlier_share:.0%})')
        size = math.degrees(float(np.linalg.norm(estimate.phi)))
        spread = math.degrees(float(self._singles_std.max()))
        if spread > max(self.agreement * size, self.agreement_floor_deg):
            return (f"the frames' own fits disagree by {spread:.3f} deg (the correction is "
                    f'{size:.3f} deg)')
        return None

    def confident(self, estimate: RotationEstimate) -> bool:
        """True when a full window's correction is worth applying: larger than
        ``min_deg`` and than ``sigma_ratio`` times the fit's own uncertainty, and trusted
        (:meth:`distrust`: little residual left, enough inliers, frames that agree to
        within ``agreement`` of the correction or ``agreement_floor_deg``)."""
        sigma = math.degrees(float(np.sqrt(np.diag(estimate.covariance)).max()))
        size = math.degrees(float(np.linalg.norm(estimate.phi)))
        return self.full and size > max(self.min_deg, self.sigma_ratio * sigma) and \
            self.distrust(estimate) is None
