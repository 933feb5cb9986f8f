"""StereoPipeline on small synthetic rigs: every backend against the geometric ground truth,
the result's contract, and one set of defaults everywhere."""
import inspect
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from sphstereo_ros import schema
from sphstereo_ros.config import DepthConfig, EacsConfig, pipeline_config, rig_to_params
from sphstereo_ros.disparity.flow.dis import DisFlow
from sphstereo_ros.disparity.metrics import disparity_metrics
from sphstereo_ros.disparity.pipeline import StereoPipeline
from sphstereo_ros.params import ConfigError, flatten, load_params_file
from sphstereo_ros.synthetic.dataset import generate_dataset
from sphstereo_ros.synthetic.reader import Dataset

ORIENTATIONS = ('left_right', 'top_bottom')
#: A small rig like the standard benchmark's (misaligned, mild photometric differences).
SMALL = {'frames': 1, 'scene': 'room', 'photometric': 'mild', 'erp_size': (128, 128),
         'fisheye_size': 160, 'misalignment_deg': (0.4, -0.7, 0.3)}


@pytest.fixture(scope='module', params=ORIENTATIONS)
def room(request, tmp_path_factory):
    """(params, frame) of a one-frame textured room dataset of that orientation."""
    folder = tmp_path_factory.mktemp(request.param) / 'data'
    generate_dataset(folder, orientation=request.param, seed=21, **SMALL)
    dataset = Dataset(folder)
    return flatten(rig_to_params(dataset.rig)), dataset.read_frame(0)


def scored(result, frame) -> dict:
    """Metrics as `sphstereo eval` takes them: ground-truth pixels that are not sky."""
    return disparity_metrics(result.disparity, frame.disparity,
                             np.isfinite(frame.disparity) & ~frame.sky)


# Bounds against the ground truth, measured on these frames (128 x 128 ERP; disparities
# up to about 16 px, median 2.2 - 2.6 px) with the default EACS settings and given a modest
# margin. Measured MAE px / D1-all % / density % / median signed error px:
#   dis (default)  left_right 0.304 / 1.50 / 95.3 / +0.004  top_bottom 0.444 / 4.20 / 96.4 / -0.015
#   dis, seed sgbm left_right 0.278 / 0.96 / 96.2 / +0.008  top_bottom 0.275 / 2.00 / 96.7 / -0.013
#   sgbm           left_right 0.271 / 0.84 / 95.3 / +0.003  top_bottom 0.227 / 1.06 / 94.8 / +0.046
#   raft_small     left_right 0.957 / 6.31 / 97.5 / +0.265  top_bottom 0.899 / 5.32 / 97.9 / -0.177
# (RAFT-small is coarse at this size: its 1/8-resolution features are 16 x 16 here.)
# name -> (MAE, D1-all, density, |median signed error|)
BOUNDS = {'dis': (0.6, 6.0, 90.0, 0.1), 'sgbm': (0.4, 2.0, 90.0, 0.1),
          'raft_small': (1.3, 9.0, 93.0, 0.4), 'dis_seeded': (0.4, 3.0, 93.0, 0.1)}


def _pipeline(params, backend, raft_weights=None):
    # the matchers' bounds: no confidence threshold (its own tests: test_confidence.py)
    overrides = {'flow.backend': backend, 'eacs.confidence_threshold': 0.0}
    if backend == 'dis_seeded':  # DIS started from SGBM where textured
        overrides = {'flow.backend': 'dis', 'flow.dis.seed': 'sgbm',
                     'flow.dis.seed_search_px': 32, 'eacs.confidence_threshold': 0.0}
    if backend == 'raft_small':
        overrides.update({'flow.raft.checkpoint': str(raft_weights),
                          'flow.raft.iterations': 12, 'flow.raft.device': 'cpu'})
    return StereoPipeline.from_config(pipeline_config({**params, **overrides}))


@pytest.mark.parametrize('backend', ['dis', 'dis_seeded', 'sgbm', 'raft_small'])
def test_every_backend_beats_its_bound_against_ground_truth(room, backend, request):
    params, frame = room
    weights = request.getfixturevalue('raft_small_weights') if backend == 'raft_small' else None
    result = _pipeline(params, backend, weights)(frame.image0, frame.image1)
    metrics = scored(result, frame)
    mae, d1, density, bias = BOUNDS[backend]
    assert metrics['MAE'] < mae and metrics['D1_all'] < d1 and metrics['density'] > density, \
        {k: round(metrics[k], 3) for k in ('MAE', 'D1_all', 'density')}
    # A sign or channel mistake would put the typical error at the size of the disparity.
    both = np.isfinite(result.disparity) & np.isfinite(frame.disparity) & ~frame.sky
    assert np.nanmedian(frame.disparity[both]) > 1.0
    assert abs(np.median(result.disparity[both] - frame.disparity[both])) < bias


def test_result_contract(room):
    params, frame = room
    pipeline = StereoPipeline.from_config(pipeline_config(params))
    result = pipeline(frame.image0, frame.image1)
    shape = (pipeline.rig.erp.height, pipeline.rig.erp.width)
    assert result.disparity.shape == result.range_m.shape == result.valid.shape == shape
    assert result.disparity.dtype == result.range_m.dtype == np.float32
    np.testing.assert_array_equal(np.isfinite(result.disparity), result.valid)
    assert not (result.valid & ~pipeline.maps.valid).any()
    assert not (result.valid & result.occluded).any()
    assert (result.disparity[result.valid] >= 0).all()
    # range is finite exactly where the disparity is positive
    np.testing.assert_array_equal(np.isfinite(result.range_m),
                                  result.valid & (np.nan_to_num(result.disparity) > 0))
    assert set(result.timings) == {'rectify', 'search', 'flow', 'eacs', 'confidence', 'range',
                                   'total'}
    assert result.timings['total'] >= result.timings['flow'] > 0
    assert 0.0 <= result.orthogonal_median <= result.orthogonal_p95
    # grey input (replicated channels) and RGB input give results of the same quality
    grey = [np.repeat(image.mean(axis=2, keepdims=True).astype(np.uint8), 3, axis=2)
            for image in (frame.image0, frame.image1)]
    assert scored(pipeline(*grey), frame)['MAE'] < 2 * scored(result, frame)['MAE'] + 0.05


def test_consistency_check_trades_density_for_accuracy(room):
    params, frame = room
    # without the check the confidence lacks the round trip's evidence: the threshold,
    # off here, would then remove other pixels
    checked, unchecked = (StereoPipeline.from_config(pipeline_config(
        {**params, 'eacs.consistency_check': check, 'eacs.confidence_threshold': 0.0}))
        for check in (True, False))
    on, off = checked(frame.image0, frame.image1), unchecked(frame.image0, frame.image1)
    assert not (on.valid & ~off.valid).any(), 'the check only removes pixels'
    assert not off.occluded.any() and on.occluded.any()
    # the rejected pixels are the worse ones: most of them lie where cam1 cannot see the
    # point or next to it (boundaries), and the error over the kept ones is smaller
    assert scored(on, frame)['MAE'] < scored(off, frame)['MAE']
    assert scored(on, frame)['density'] < scored(off, frame)['density']


def test_defaults_come_from_the_schema_in_every_place(repo_root):
    params = {**load_params_file(repo_root / 'config' / 'left_right.yaml')}
    pipeline = StereoPipeline.from_config(pipeline_config(params))
    assert pipeline.backend.name == schema.spec('flow.backend').default == 'dis'
    # the shipped rig files set the range limits on purpose, so that max_disparity and the
    # points mean something (docs/node.md, "Reading the outputs")
    assert pipeline.eacs == EacsConfig()
    assert pipeline.depth == DepthConfig(min_range_m=0.5, max_range_m=20.0)
    for key in schema.keys('eacs'):
        assert getattr(pipeline.eacs, key) == schema.spec(f'eacs.{key}').default, key
    assert schema.spec('depth.min_range_m').default == 0.0 and pipeline.min_range_m == 0.5
    # the backend is built with DisFlow's own defaults, so the node and the command line
    # run the same DIS
    # and the real-time profile (README, "Profiles"): DIS stops at half resolution, the
    # backward flow one level coarser
    realtime = DisFlow(finest_scale=1, backward_finest_scale=2)
    assert pipeline.backend.params == realtime.params
    assert (pipeline.backend.match_brightness, pipeline.backend.blur_sigma) == \
        (DisFlow().match_brightness, DisFlow().blur_sigma)
    # every backend's keyword defaults are the schema's, and so are the config objects'
    from sphstereo_ros.disparity.flow.raft import RaftFlow
    from sphstereo_ros.disparity.flow.sgbm import SgbmFlow
    for family, cls in (('dis', DisFlow), ('sgbm', SgbmFlow), ('raft', RaftFlow)):
        options = {name: p.default for name, p in inspect.signature(cls.__init__).parameters.items()
                   if p.kind is inspect.Parameter.KEYWORD_ONLY and name != 'axis'}
        assert options == schema.defaults(f'flow.{family}'), family
    # the node declares the schema itself
    from sphstereo_ros.ros.node_params import SPECS
    assert SPECS is schema.SPECS
    # the shipped rig files leave the other pipeline settings at their defaults
    pipeline_keys = {s.name: s.default for s in schema.PIPELINE_SPECS}
    pipeline_keys.update({'depth.min_range_m': 0.5, 'depth.max_range_m': 20.0,
                          'flow.dis.finest_scale': 1, 'flow.dis.backward_finest_scale': 2})
    for name in ('left_right.yaml', 'top_bottom.yaml'):
        flat = flatten(yaml.safe_load(Path(repo_root / 'config' / name).read_text()))
        for key, value in flat.items():
            short = key.split('ros__parameters.', 1)[-1]
            if short in pipeline_keys:
                assert value == pipeline_keys[short], (name, short)


@pytest.mark.parametrize('key, value, message', [
    ('eacs.consistency_px', -1.0, 'eacs.consistency_px: got -1.0, expected number >= 0 and '
     '<= 1000'),
    ('eacs.speckle_size', -1, 'eacs.speckle_size: got -1, expected integer >= 0'),
    ('eacs.speckle_size', 2.5, 'eacs.speckle_size: got 2.5, expected integer >= 0'),
    ('eacs.speckle_range_px', -0.5, 'eacs.speckle_range_px: got -0.5, expected number >= 0'),
    ('flow.backend', 'no_such_backend', re.escape("flow.backend: got 'no_such_backend', "
                                                  f"expected {' | '.join(schema.BACKENDS)}")),
    ('flow.dis.blur_sigma', -0.5, r'flow.dis.blur_sigma: got -0.5, expected number >= 0 and '
     '<= 5'),
    ('flow.dis.blur_sigma', 100.0, 'flow.dis.blur_sigma: got 100.0, expected number >= 0 and '
     '<= 5'),  # one frame took 2.4 s at 100
    ('flow.dis.match_brightness', 'yes', "flow.dis.match_brightness: got 'yes', expected "
     r'true \| false'),
    ('flow.dis.patch_stride', 9, 'patch_stride must be <= patch_size 8'),  # DIS's own check
    ('eacs.consistancy_px', 0.5, 'eacs.consistancy_px: unknown parameter; known are '
     'eacs.consistency_check, eacs.consistency_px'),
    ('depth.min_range', 5.0, 'depth.min_range: unknown parameter'),
    ('flow.backnd', 'sgbm', re.escape('flow.backnd: unknown parameter; known are flow.backend '
                                      f"and flow.<{' | '.join(schema.FLOW_FAMILIES)}>.<option>")),
    ('flow.dis.finest', 1, r'flow.dis.finest: unknown parameter; the flow.dis.\* options are '
     'preset, finest_scale'),
    ('flow.sgbm.blocksize', 5, r'flow.sgbm.blocksize: unknown parameter; the flow.sgbm.\*'),
    ('flow.dis.axis', 1, 'flow.dis.axis: unknown parameter'),  # the rig's, not a setting
    ('flow', 3, r'flow: got 3, expected a mapping of flow.\* settings'),
    ('eacs', [1], r'eacs: got \[1\], expected a mapping of eacs.\* settings'),
    ('flow.dis.finest_scale', 9, r"erp.width x erp.height: 128 x 128 is too small for flow "
     r"backend 'dis' as set \(finest_scale 9 is "
     'above the coarsest pyramid level'),
    ('flow.dis.backward_finest_scale', 9, 'backward_finest_scale 9 is above the coarsest'),
])
def test_bad_pipeline_parameters_name_the_key(room, key, value, message):
    params, _ = room
    with pytest.raises((ValueError, ConfigError), match=message):
        StereoPipeline.from_config(pipeline_config({**params, key: value}))


def test_a_rig_whose_cameras_share_no_erp_pixel_is_refused():
    import dataclasses
    from sphstereo_ros.disparity.flow.base import make_backend
    from sphstereo_ros.geometry.rig import make_rig
    rig = make_rig(fisheye_size=160, erp_size=(96, 96))
    StereoPipeline(rig=rig, backend=make_backend('dis'))  # the rig itself is fine
    thrown = dataclasses.replace(rig, cam0=dataclasses.replace(rig.cam0,
                                                               distortion=(1e6, 0, 0, 0)))
    with pytest.raises(ValueError, match='no pixel of the ERP grid is seen by both cameras'):
        StereoPipeline(rig=thrown, backend=make_backend('dis'))
