"""A smooth random texture rendered analytically, for flow tests with exactly known motion.

`shifted_pair` renders the texture twice: image1's content is image0's moved by `shift`
pixels, so the true flow from image0 to image1 is `shift` everywhere (apart from the strip
of new content entering at one border). The tests below check the generator itself.
"""
import numpy as np

# Wavelengths of the sinusoids, pixels: long enough to stay smooth after uint8 rounding,
# short enough to give every 8x8 patch texture in both directions.
_WAVELENGTHS_PX = (5.0, 30.0)
_COMPONENTS = 24


def texture(xs: np.ndarray, ys: np.ndarray, *, seed: int, channels: int = 1) -> np.ndarray:
    """float64 texture values in about [20, 235] at pixel coordinates xs, ys (same shape S).

    Returns shape S for channels == 1, S + (channels,) otherwise (one texture per channel).
    """
    rng = np.random.default_rng(seed)
    planes = []
    for _ in range(channels):
        wavelength = rng.uniform(*_WAVELENGTHS_PX, size=_COMPONENTS)
        direction = rng.uniform(0.0, np.pi, size=_COMPONENTS)
        phase = rng.uniform(0.0, 2.0 * np.pi, size=_COMPONENTS)
        kx = 2.0 * np.pi * np.cos(direction) / wavelength
        ky = 2.0 * np.pi * np.sin(direction) / wavelength
        waves = np.sin(xs[..., None] * kx + ys[..., None] * ky + phase)
        planes.append(127.5 + 105.0 * waves.sum(axis=-1) / np.sqrt(2.0 * _COMPONENTS))
    values = np.stack(planes, axis=-1) if channels > 1 else planes[0]
    return np.clip(values, 0.0, 255.0)


def shifted_pair(shape: tuple[int, int], shift: tuple[float, float], *, seed: int = 0,
                 channels: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """uint8 images (H, W) or (H, W, 3) where image1(u, v) = image0(u - su, v - sv).

    shift = (su, sv) pixels: content seen at (u0, v0) in image0 is at (u0 + su, v0 + sv) in
    image1, so the true flow is (su, sv).
    """
    v, u = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)
    image0 = texture(u, v, seed=seed, channels=channels)
    image1 = texture(u - shift[0], v - shift[1], seed=seed, channels=channels)
    return np.rint(image0).astype(np.uint8), np.rint(image1).astype(np.uint8)


def test_integer_shift_moves_content_by_exactly_that_many_pixels():
    image0, image1 = shifted_pair((40, 50), (3.0, -2.0), seed=5)
    # content at (u0, v0) in image0 must be at (u0 + 3, v0 - 2) in image1
    np.testing.assert_array_equal(image1[0:38, 3:50], image0[2:40, 0:47])


def test_texture_has_contrast_in_every_patch():
    image0, _ = shifted_pair((64, 64), (0.0, 0.0), seed=1, channels=3)
    assert image0.shape == (64, 64, 3)
    patches = image0[..., 0].reshape(8, 8, 8, 8).transpose(0, 2, 1, 3).reshape(64, 64)
    assert patches.std(axis=1).min() > 10.0
