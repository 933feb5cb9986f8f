"""OpenCV's Dense Inverse Search optical flow (Kroeger et al., ECCV 2016): CPU, no weights.

The default backend where no RAFT weights exist. Every parameter of `cv2.DISOpticalFlow`
is an option so the accuracy / speed trade-off can be tuned from the config; an option
left at None keeps the value of the chosen preset (`DisFlow.params` shows what is in use).

Preset values in OpenCV 5.1 (finest_scale, patch_size, patch_stride,
gradient_descent_iterations, variational_refinement_iterations):
ultrafast (2, 8, 4, 12, 0), fast (2, 8, 4, 16, 5), medium (1, 8, 3, 25, 5); all three use
coarsest_scale -1 (automatic), alpha 20, gamma 10, delta 5, epsilon 0.01, mean
normalisation and spatial propagation on.

Two steps before matching are options too: `match_brightness` maps image1's grey levels
onto image0's mean and standard deviation (the two cameras of a rig rarely share
exposure and gain; DIS's patch mean normalisation removes an offset, not a gain), and
`blur_sigma` smooths both grey images (sensor noise against weak texture).

The defaults are the result of `benchmarks/experiments/tune_dis.py` on the standard synthetic benchmark
(docs/accuracy.md): the ultrafast preset at full resolution (finest_scale 0) with patches
every 3 pixels (patch_stride 3) and matched brightness. Finer settings (the medium preset,
variational refinement) are about as accurate per pixel there but cost more than the time
budget of a forward and a backward flow per frame.
"""
from __future__ import annotations

import math
import threading

import cv2
import numpy as np

from ...schema import defaults, spec
from .base import FlowBackend, check_image_pair, check_option, gradient_energy, to_gray
from .sgbm import SgbmFlow

#: The defaults of every option: the schema's ``flow.dis.*`` (sphstereo_ros.schema).
DEFAULTS = defaults('flow.dis')
SEEDS = spec('flow.dis.seed').choices
#: The schema's ``flow.dis.preset`` choices -> OpenCV's presets.
PRESETS = {name: getattr(cv2, f'DISOPTICAL_FLOW_PRESET_{name.upper()}')
           for name in spec('flow.dis.preset').choices}

#: OpenCV builds before 4.13 have no DISOpticalFlow.setCoarsestScale: there the coarsest
#: level always follows the image size, and the option coarsest_scale is refused.
HAS_COARSEST_SCALE = hasattr(cv2.DISOpticalFlow, 'setCoarsestScale')

# option name -> (cv2 setter suffix, python type, smallest allowed value)
_PARAMETERS = {
    'finest_scale': ('FinestScale', int, 0),
    **({'coarsest_scale': ('CoarsestScale', int, -1)} if HAS_COARSEST_SCALE else {}),
    'patch_size': ('PatchSize', int, 1),
    'patch_stride': ('PatchStride', int, 1),
    'gradient_descent_iterations': ('GradientDescentIterations', int, 1),
    'variational_refinement_iterations': ('VariationalRefinementIterations', int, 0),
    'variational_refinement_alpha': ('VariationalRefinementAlpha', float, 0.0),
    'variational_refinement_gamma': ('VariationalRefinementGamma', float, 0.0),
    'variational_refinement_delta': ('VariationalRefinementDelta', float, 0.0),
    'variational_refinement_epsilon': ('VariationalRefinementEpsilon', float, 0.0),
    'use_mean_normalization': ('UseMeanNormalization', bool, False),
    'use_spatial_propagation': ('UseSpatialPropagation', bool, False),
}


class DisFlow(FlowBackend):
    """Dense Inverse Search flow on the grey images (RGB is converted inside).

    Keyword options (None = keep the preset's value; ranges checked at construction;
    the defaults are the schema's ``flow.dis.*``):
        preset: 'ultrafast' | 'fast' | 'medium' (default 'ultrafast').
        finest_scale: finest pyramid level used, 0 = full resolution (>= 0). Default 0, not
            the preset's: stopping at a coarser level costs sub-pixel accuracy, which
            disparity needs more than speed.
        coarsest_scale: coarsest pyramid level, -1 = chosen from the image size (>= -1).
        patch_size: side of the matched patches in pixels (>= 1).
        patch_stride: distance between patches in pixels (1 .. patch_size). Default 3, not
            the preset's (ultrafast's and fast's 4).
        gradient_descent_iterations: inverse-search iterations per patch (>= 1).
        variational_refinement_iterations: refinement iterations per level, 0 = off (>= 0).
        variational_refinement_alpha: smoothness weight (>= 0).
        variational_refinement_gamma: gradient-constancy weight (>= 0).
        variational_refinement_delta: colour-constancy weight (>= 0).
        variational_refinement_epsilon: robust-penalty epsilon (>= 0).
        use_mean_normalization: normalise patch means (robust to brightness changes).
        use_spatial_propagation: propagate good patch matches to neighbours.
        match_brightness: before matching, map image1's grey levels linearly onto the mean
            and standard deviation of image0's (default True).
        blur_sigma: standard deviation in pixels of a Gaussian applied to both grey images
            before matching, 0 = none (>= 0, default 0).
        backward_finest_scale: finest pyramid level of the backward flow (cam1 -> cam0),
            which only the forward-backward check uses; None = the same as
            ``finest_scale``. A coarser backward flow (a larger number) makes the check
            cheaper: one level up costs about a quarter of the time.
        seed: 'search' (default) | 'none' | 'sgbm'. 'search': start DIS from the
            pipeline's full-range search (:mod:`sphstereo_ros.disparity.search`) where it
            has an answer, from zero elsewhere; without a search (``search.enabled``
            false, or DIS called on its own) DIS starts from zero, as with 'none'.
            'sgbm': start DIS from OpenCV semi-global matching along
            the epipolar lines (the ``sgbm`` backend with its defaults) at full resolution
            where the image has texture, and from zero elsewhere. SGBM's search finds the large disparities of
            near objects that DIS's coarse-to-fine search loses; on weak texture its
            matches are wrong, hence the texture rule. Costs SGBM's forward and backward
            matching per frame (docs/accuracy.md, "What DIS can reach").
        seed_search_px: SGBM's search range, pixels, a multiple of 16 (default 96); the
            images must be longer than that along the disparity axis.
        seed_texture: where the mean squared grey-level gradient along the disparity axis
            (3 x 3 Sobel, averaged over 9 x 9 pixels) is at most this, no seed (>= 0,
            default 50).
        axis: disparity axis (0: along u, 1: along v); the pipeline passes the rig's. Only
            the seed uses it.
    """

    name = 'dis'
    uses_axis = True

    def __init__(self, *, preset: str = DEFAULTS['preset'],
                 finest_scale: int | None = DEFAULTS['finest_scale'],
                 coarsest_scale: int | None = DEFAULTS['coarsest_scale'],
                 patch_size: int | None = DEFAULTS['patch_size'],
                 patch_stride: int | None = DEFAULTS['patch_stride'],
                 gradient_descent_iterations: int | None = DEFAULTS['gradient_descent_iterations'],
                 variational_refinement_iterations: int | None = (
                     DEFAULTS['variational_refinement_iterations']),
                 variational_refinement_alpha: float | None = (
                     DEFAULTS['variational_refinement_alpha']),
                 variational_refinement_gamma: float | None = (
                     DEFAULTS['variational_refinement_gamma']),
                 variational_refinement_delta: float | None = (
                     DEFAULTS['variational_refinement_delta']),
                 variational_refinement_epsilon: float | None = (
                     DEFAULTS['variational_refinement_epsilon']),
                 use_mean_normalization: bool | None = DEFAULTS['use_mean_normalization'],
                 use_spatial_propagation: bool | None = DEFAULTS['use_spatial_propagation'],
                 match_brightness: bool = DEFAULTS['match_brightness'],
                 blur_sigma: float = DEFAULTS['blur_sigma'],
                 backward_finest_scale: int | None = DEFAULTS['backward_finest_scale'],
                 seed: str = DEFAULTS['seed'], seed_search_px: int = DEFAULTS['seed_search_px'],
                 seed_texture: float = DEFAULTS['seed_texture'], axis: int = 0):
        if preset not in PRESETS:
            raise ValueError(f'preset must be one of {tuple(PRESETS)}, got {preset!r}')
        if coarsest_scale is not None and not HAS_COARSEST_SCALE:
            raise ValueError(f'coarsest_scale needs OpenCV 4.13 or newer '
                             f'(DISOpticalFlow.setCoarsestScale); this is OpenCV '
                             f'{cv2.__version__}: leave it unset')
        overrides = {k: v for k, v in locals().items() if k in _PARAMETERS and v is not None}
        if seed not in SEEDS:
            raise ValueError(f'seed must be one of {SEEDS}, got {seed!r}')
        if axis not in (0, 1):
            raise ValueError(f'axis must be 0 or 1, got {axis!r}')
        self.seed, self.axis = seed, axis
        #: True with ``seed: search``: `forward_backward` takes the search's start.
        self.takes_start = seed == 'search'
        self.seed_texture = check_option('seed_texture', seed_texture, float, 0.0)
        seed_search_px = check_option('seed_search_px', seed_search_px, int, 16)
        if seed_search_px % 16:
            raise ValueError(f'seed_search_px must be a multiple of 16, got {seed_search_px}')
        self.seed_search_px = seed_search_px
        self._sgbm = (SgbmFlow(axis=axis, num_disparities=seed_search_px)
                      if seed == 'sgbm' else None)
        self.preset = preset
        self.match_brightness = check_option('match_brightness', match_brightness, bool, False)
        self.blur_sigma = check_option('blur_sigma', blur_sigma, float, 0.0)
        self._dis = cv2.DISOpticalFlow_create(PRESETS[preset])
        for option, value in overrides.items():
            suffix, kind, minimum = _PARAMETERS[option]
            getattr(self._dis, 'set' + suffix)(check_option(option, value, kind, minimum))
        params = _read(self._dis)
        if params['patch_stride'] > params['patch_size']:
            raise ValueError(f"patch_stride must be <= patch_size {params['patch_size']}, "
                             f"got {params['patch_stride']}")
        # The backward flow has its own DIS object (its own buffers): the two directions
        # are computed at once in two threads (forward_backward).
        backward = (params['finest_scale'] if backward_finest_scale is None else
                    check_option('backward_finest_scale', backward_finest_scale, int, 0))
        self._dis_backward = cv2.DISOpticalFlow_create(PRESETS[preset])
        for option, value in {**params, 'finest_scale': backward}.items():
            getattr(self._dis_backward, 'set' + _PARAMETERS[option][0])(value)
        self.concurrent = True
        self.threads_started = 0  # backward flows computed in a thread of their own

    @property
    def params(self) -> dict:
        """The parameter values in use, read back from OpenCV: option name -> value."""
        return {**_read(self._dis), 'backward_finest_scale': self._dis_backward.getFinestScale()}

    def forward_backward(self, image0: np.ndarray, image1: np.ndarray, *,
                         start=None) -> tuple[np.ndarray, np.ndarray]:
        """Both flows of :meth:`FlowBackend.forward_backward`, the backward one in a
        thread of its own while this one computes the forward one: OpenCV releases the
        GIL in DIS, and its own threads do not fill two cores (3 ms of 38 at 640 x 640
        on two cores, docs/benchmarks.md). The same flows as one after the other, bit for
        bit (each direction has its own DIS object; SGBM's seeds, one object, are made
        before the threads start). ``concurrent`` False: one after the other."""
        check_image_pair(image0, image1)
        self.check_size(*image0.shape[:2])  # here, not in the threads: nothing shared there
        if start is not None:
            seeds, starts = (None, None), start
        else:  # SGBM's seeds first, one after the other (one SGBM object)
            seeds = (self._seed_flow(image0, image1),
                     self._seed_flow(image0, image1, backward=True))
            starts = (None, None)
        forward = lambda: self._calc(self._dis, image0, image1, seeds[0],  # noqa: E731
                                     start=starts[0])
        backward = lambda: self._calc(self._dis_backward, image1, image0,  # noqa: E731
                                      seeds[1], start=starts[1])
        if not self.concurrent:
            return forward(), backward()
        # A plain thread a pair (some 0.1 ms), not a pool: nothing is left behind to be
        # finalised (a pool's clean-up runs at garbage collection, where a signal's
        # exception can only be printed as ignored)
        answer = []

        def run_backward():
            try:
                answer.append(backward())
            except BaseException as exc:  # re-raised in the caller's thread
                answer.append(exc)
        thread = threading.Thread(target=run_backward, name='dis_backward', daemon=True)
        thread.start()
        self.threads_started += 1
        try:
            first = forward()
        finally:
            thread.join()  # never left running behind an exception
        if isinstance(answer[0], BaseException):
            raise answer[0]
        return first, answer[0]

    def _flow(self, image0: np.ndarray, image1: np.ndarray) -> np.ndarray:
        self.check_size(*image0.shape[:2])
        return self._calc(self._dis, image0, image1, self._seed_flow(image0, image1))

    def _backward(self, image0: np.ndarray, image1: np.ndarray) -> np.ndarray:
        self.check_size(*image0.shape[:2])
        return self._calc(self._dis_backward, image1, image0,
                          self._seed_flow(image0, image1, backward=True))

    def _flow_from(self, image0, image1, start):
        self.check_size(*image0.shape[:2])
        return self._calc(self._dis, image0, image1, start=start)

    def _backward_from(self, image0, image1, start):
        self.check_size(*image0.shape[:2])
        return self._calc(self._dis_backward, image1, image0, start=start)

    def _seed_flow(self, image0: np.ndarray, image1: np.ndarray, *, backward: bool = False):
        """SGBM's flow of the pair (from image1 back to image0 with ``backward``), or None
        without a seed."""
        if self._sgbm is None:
            return None
        return (self._sgbm.backward if backward else self._sgbm)(image0, image1)

    def check_size(self, height: int, width: int) -> None:
        """ValueError unless DIS (and the seed's search) can work on height x width images.

        OpenCV's DIS builds its pyramid down to a level chosen from the image size and the
        patch size (or ``coarsest_scale``, if smaller). Asked for a finest level above
        that, it silently replaces ``finest_scale`` and ``patch_size`` by values of its own
        choosing; this refuses such a setting instead.
        """
        patch = self._dis.getPatchSize()
        if min(height, width) < 2 * patch:  # OpenCV's own error for this is cryptic
            raise ValueError(f'dis with patch_size {patch} needs images of at least '
                             f'{2 * patch}x{2 * patch} pixels, got {height}x{width}')
        coarsest = self._dis.getCoarsestScale() if HAS_COARSEST_SCALE else -1
        levels = pyramid_levels(height, width, patch, coarsest)
        for option, dis in (('finest_scale', self._dis),
                            ('backward_finest_scale', self._dis_backward)):
            if dis.getFinestScale() > levels:
                raise ValueError(
                    f'{option} {dis.getFinestScale()} is above the coarsest pyramid level '
                    f'{levels} of DIS on {width} x {height} images (patch_size {patch}, '
                    f'coarsest_scale {coarsest}); use at most {levels}')
        if self._sgbm is not None and (height, width)[1 - self.axis] < self._sgbm.min_length:
            raise ValueError(f'dis with seed sgbm and seed_search_px {self.seed_search_px} '
                             f'needs images of at least {self._sgbm.min_length} pixels along '
                             f'the disparity axis {self.axis}, got {height}x{width}')

    def _calc(self, dis, image0: np.ndarray, image1: np.ndarray,
              seed_flow: np.ndarray | None = None, *,
              start: np.ndarray | None = None) -> np.ndarray:
        """DIS's flow from image0 to image1, started from SGBM's ``seed_flow`` (where
        textured) or from ``start`` as it is (DIS writes its answer into a C-contiguous
        float32 ``start``: pass one of your own), else from zero."""
        grey0, grey1 = self.prepare(image0, image1)
        if seed_flow is not None:
            start = self.start_flow(seed_flow, grey0)
        elif start is not None and not (start.dtype == np.float32 and
                                        start.flags.c_contiguous and start.flags.writeable):
            start = np.array(start, np.float32, order='C')
        return np.asarray(dis.calc(grey0, grey1, start), dtype=np.float32)

    def start_flow(self, sgbm_flow: np.ndarray, grey: np.ndarray) -> np.ndarray:
        """DIS's initial flow from SGBM's flow out of the uint8 ``grey`` image: SGBM's
        value along the axis where it has one and ``grey`` has texture (``seed_texture``),
        0 elsewhere and across the axis."""
        energy = gradient_energy(grey, dx=int(self.axis == 0), dy=int(self.axis == 1))
        along = sgbm_flow[..., self.axis]
        start = np.zeros(sgbm_flow.shape, np.float32)
        start[..., self.axis] = np.where(np.isfinite(along) & (energy > self.seed_texture),
                                         along, np.float32(0.0))
        return start

    def prepare(self, image0: np.ndarray, image1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The uint8 grey pair DIS matches: grey, brightness of image1 matched, blurred."""
        grey0, grey1 = to_gray(image0), to_gray(image1)
        if self.match_brightness:
            grey1 = match_brightness(grey1, grey0)
        if self.blur_sigma > 0:
            grey0, grey1 = (cv2.GaussianBlur(g, (0, 0), self.blur_sigma) for g in (grey0, grey1))
        return grey0, grey1


def pyramid_levels(height: int, width: int, patch_size: int, coarsest_scale: int = -1) -> int:
    """The coarsest pyramid level OpenCV's DIS uses on height x width images: the level
    it chooses from the size and ``patch_size`` (a coarsest motion search of about a
    quarter of the longer side, patches no larger than the level's shorter side), or
    ``coarsest_scale`` where that is set (>= 0) and smaller."""
    chosen = min(int(math.log(max(height, width) / (4.0 * patch_size)) / math.log(2.0) + 0.5),
                 int(math.log(min(height, width) / patch_size) / math.log(2.0)))
    return chosen if coarsest_scale < 0 else min(chosen, coarsest_scale)


def _read(dis) -> dict:
    return {option: kind(getattr(dis, 'get' + suffix)())
            for option, (suffix, kind, _) in _PARAMETERS.items()}


def match_brightness(image: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """uint8 ``image`` mapped linearly so its mean and standard deviation are ``reference``'s.

    Both are uint8 grey arrays; a flat image (standard deviation 0) is only shifted.
    """
    mean, std = cv2.meanStdDev(image)
    ref_mean, ref_std = cv2.meanStdDev(reference)
    gain = float(ref_std[0, 0] / std[0, 0]) if std[0, 0] > 0 else 1.0
    offset = float(ref_mean[0, 0]) - gain * float(mean[0, 0])
    # The map of each of the 256 grey levels (float32, rounded half up, clipped),
    # applied as a table: the same bytes as computing it per pixel, in a quarter of the time.
    levels = np.arange(256, dtype=np.float32) * np.float32(gain) + np.float32(offset + 0.5)
    return cv2.LUT(np.ascontiguousarray(image), np.clip(levels, 0, 255).astype(np.uint8))

