"""Fisheye (or 360) images of a scene through the rig, with photometric effects.

Each camera pixel is sampled by s x s sub-pixel rays at fixed offsets
((j + 0.5) / s - 0.5 pixels about the centre) and their colours averaged.
Rays come from `camera_models.unproject` in the camera's own frame; cam1's
rays are turned into the world (= cam0) frame with R^T and start at
`rig.cam1_centre`. Sub-samples outside the lens field of view are black.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..geometry.camera_models import CameraParams, unproject
from .textures import shade_sky, shade_surfaces
from .tracer import Scene, map_chunks, nearest_hits


@dataclass(frozen=True, kw_only=True)
class Photometric:
    """Per-camera photometric model: out = gain * grey + offset + N(0, noise_sigma).

    gain: unitless (> 0); offset and noise_sigma: grey levels of the 8-bit output.
    """

    gain: float = 1.0
    offset: float = 0.0
    noise_sigma: float = 0.0

    def __post_init__(self):
        if not float(self.gain) > 0.0:
            raise ValueError(f'gain: expected a positive number, got {self.gain!r}')
        if not float(self.noise_sigma) >= 0.0:
            raise ValueError(f'noise_sigma: expected >= 0 grey levels, got {self.noise_sigma!r}')
        if not np.isfinite(float(self.offset)):
            raise ValueError(f'offset: expected a finite number of grey levels, '
                             f'got {self.offset!r}')

    def apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(H, W, 3) float64 RGB in [0, 1] -> (H, W, 3) uint8 with gain, offset, noise."""
        grey = self.gain * 255.0 * image + self.offset
        if self.noise_sigma > 0.0:
            grey = grey + rng.normal(0.0, self.noise_sigma, size=image.shape)
        return np.clip(np.rint(grey), 0, 255).astype(np.uint8)


def pixel_pitch(camera: CameraParams) -> float:
    """Radians between the rays of the two pixels right of the image centre."""
    centre = np.array([[camera.width / 2.0, camera.height / 2.0],
                       [camera.width / 2.0 + 1.0, camera.height / 2.0]])
    rays, _ = unproject(centre, camera)
    return float(np.arccos(np.clip(rays[0] @ rays[1], -1.0, 1.0)))


def lod_pitch(rig) -> float:
    """One texture level-of-detail pitch (radians per pixel) for both cameras.

    The coarsest of the two cameras and the ERP grid sets it: both cameras
    then see the same texture, and no detail is finer than the ERP images
    that stereo is computed on (finer detail would only alias there).
    """
    grid = rig.erp
    return max(pixel_pitch(rig.cam0), pixel_pitch(rig.cam1), grid.delta_alpha, grid.delta_beta)


def sample_offsets(supersampling: int) -> np.ndarray:
    """(s*s, 2) fixed sub-pixel (du, dv) offsets, pixels, symmetric about 0."""
    if not isinstance(supersampling, (int, np.integer)) or supersampling < 1:
        raise ValueError(f'supersampling: expected a positive integer, got {supersampling!r}')
    steps = (np.arange(supersampling) + 0.5) / supersampling - 0.5
    du, dv = np.meshgrid(steps, steps, indexing='xy')
    return np.stack([du.ravel(), dv.ravel()], axis=-1)


def colour_of_rays(scene: Scene, origin: np.ndarray, dirs: np.ndarray,
                   pitch: float) -> np.ndarray:
    """(N, 3) float64 RGB in [0, 1] seen along unit world rays (N, 3) from origin (3,).

    A miss shows the sky, or black in a scene without one. Single-threaded.
    """
    distance, primitive = nearest_hits(scene, origin, dirs)
    hit = primitive >= 0
    colour = np.zeros(dirs.shape)
    points = origin + distance[hit, None] * dirs[hit]
    colour[hit] = shade_surfaces(scene, primitive[hit], points, pitch)
    if scene.sky is not None:
        colour[~hit] = shade_sky(scene.sky, dirs[~hit], pitch)
    return colour


def _sample_pixels(width: int, offsets: np.ndarray, part: slice) -> np.ndarray:
    """(n, 2) float64 (u, v) of sub-samples part.start..part.stop-1 (pixel-major order)."""
    pixel, sample = np.divmod(np.arange(part.start, part.stop), len(offsets))
    v, u = np.divmod(pixel, width)
    return np.stack([u, v], axis=-1).astype(np.float64) + offsets[sample]


@lru_cache(maxsize=2)
def camera_rays(camera: CameraParams, supersampling: int) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel rays of a camera, cached (a dataset reuses one rig for every frame).

    Returns (rays (H*W*s*s, 3) float64 unit rays in the camera frame, valid
    (H*W*s*s,) bool), ordered by row, column, then sub-sample; read-only.
    """
    offsets = sample_offsets(supersampling)
    count = camera.width * camera.height * len(offsets)
    rays = np.empty((count, 3))
    valid = np.empty(count, dtype=bool)

    def run(part: slice) -> None:
        rays[part], valid[part] = unproject(_sample_pixels(camera.width, offsets, part), camera)

    map_chunks(run, count, chunk=1 << 16)
    rays.flags.writeable = False
    valid.flags.writeable = False
    return rays, valid


def render_linear(scene: Scene, rig, cam: int, *, supersampling: int = 2) -> np.ndarray:
    """(H, W, 3) float64 RGB in [0, 1] of camera `cam` (0 or 1) of `rig`, anti-aliased."""
    if cam not in (0, 1):
        raise ValueError(f'cam: expected 0 or 1, got {cam!r}')
    camera = rig.cam0 if cam == 0 else rig.cam1
    rays, valid = camera_rays(camera, supersampling)
    samples = supersampling * supersampling
    # rays_in_cam0 = R^T @ rays_in_cam1, written for row vectors.
    rotation = np.eye(3) if cam == 0 else np.asarray(rig.rotation, dtype=np.float64)
    origin = np.zeros(3) if cam == 0 else np.asarray(rig.cam1_centre, dtype=np.float64)
    pitch = lod_pitch(rig)
    image = np.empty((camera.height * camera.width, 3))

    def run(pixels: slice) -> None:
        rows = slice(pixels.start * samples, pixels.stop * samples)
        seen = valid[rows]
        colours = np.zeros((seen.size, 3))
        colours[seen] = colour_of_rays(scene, origin, rays[rows][seen] @ rotation, pitch)
        image[pixels] = colours.reshape(-1, samples, 3).mean(axis=1)

    map_chunks(run, image.shape[0], chunk=max(1, (1 << 14) // samples))
    return image.reshape(camera.height, camera.width, 3)


def render_camera(scene: Scene, rig, cam: int, *, supersampling: int = 2,
                  photometric: Photometric | None = None,
                  rng: np.random.Generator | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB image of camera `cam` of `rig` (H, W: that camera's size).

    photometric: gain, offset and noise applied to the 8-bit image (None: none).
    rng: source of the noise (required when photometric.noise_sigma > 0).
    """
    photometric = photometric or Photometric()
    if photometric.noise_sigma > 0.0 and rng is None:
        raise ValueError('rng: expected a numpy Generator when noise_sigma > 0, got None')
    linear = render_linear(scene, rig, cam, supersampling=supersampling)
    return photometric.apply(linear, rng)


def render_pair(scene: Scene, rig, *, supersampling: int = 2,
                photometric: tuple[Photometric, Photometric] | None = None,
                seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(image0, image1), each (H, W, 3) uint8, of both cameras; noise seeded by `seed`."""
    photometric = photometric or (Photometric(), Photometric())
    rngs = np.random.default_rng(np.random.SeedSequence([seed, 0x9407])).spawn(2)
    return tuple(render_camera(scene, rig, cam, supersampling=supersampling,
                               photometric=photometric[cam], rng=rngs[cam]) for cam in (0, 1))
