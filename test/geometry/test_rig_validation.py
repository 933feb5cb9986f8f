"""Validation of the rig configuration (params.py, rig.py, camera_models.py).

Every rejected value must come with a message that names the key, the value
and what is allowed (docs/conventions.md, "Frames and rig"; params.py schema table).
"""
import math
import re

import numpy as np
import pytest
import yaml

from sphstereo_ros.config import load_rig, rig_from_params, rig_to_params, write_params
from sphstereo_ros.geometry.camera_models import MODELS
from sphstereo_ros.geometry.rig import (ConfigError, Rig, make_rig, rect_rotation,
                                        rotation_from_euler_deg)
from sphstereo_ros.params import flatten, load_params_file
from test_camera_models import EXAMPLES

DELETE = object()
IDENTITY = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
SIZE = 96


def _scaled(cam) -> tuple[list, list]:
    """(intrinsics, distortion) of example camera ``cam`` on a SIZE x SIZE image."""
    sx, sy = SIZE / cam.width, SIZE / cam.height
    scale = [sx, sy, sx, sy][:len(cam.intrinsics)]
    return [v * s for v, s in zip(cam.intrinsics, scale)], list(cam.distortion)


#: A valid camera of each model of the registry for a 96 x 96 image (intrinsics,
#: distortion): the examples of the camera model tests, scaled.
CAMERAS = {name: _scaled(cam) for name, cam in EXAMPLES.items()}


def _params(changes=None):
    """Flat parameters of a valid small left_right rig, with ``changes`` applied."""
    flat = flatten(rig_to_params(make_rig(fisheye_size=SIZE, erp_size=(32, 24))))
    for key, value in (changes or {}).items():
        if value is DELETE:
            flat.pop(key, None)
        else:
            flat[key] = value
    return flat


def _rejects(changes, *patterns):
    """Assert that ``changes`` fail with a ConfigError matching every regex pattern."""
    with pytest.raises(ConfigError) as caught:
        rig_from_params(_params(changes))
    for pattern in patterns:
        assert re.search(pattern, str(caught.value)), (pattern, str(caught.value))
    return str(caught.value)


def _camera(name, model):
    intrinsics, distortion = CAMERAS[model]
    fov = {} if MODELS[model].max_fov_deg > 180 else {f'{name}.fov_deg': EXAMPLES[model].fov_deg}
    return {f'{name}.model': model, f'{name}.intrinsics': list(intrinsics),
            f'{name}.distortion': list(distortion), **fov}


def _translation(direction, baseline=0.25):
    """``t`` of ``T_cam1_cam0`` with identity R for cam1 at ``baseline * direction``."""
    d = np.asarray(direction, float)
    return [float(v) for v in -baseline * d / np.linalg.norm(d)]


@pytest.mark.parametrize('model', sorted(CAMERAS))
def test_every_model_loads(model):
    rig = rig_from_params(_params(_camera('cam0', model)))
    assert rig.cam0.model == model
    assert list(rig.cam0.intrinsics) == CAMERAS[model][0]
    assert list(rig.cam0.distortion) == CAMERAS[model][1]


def test_unknown_model():
    _rejects({'cam0.model': 'no_such_model'}, r"cam0\.model: got 'no_such_model'",
             'expected one of ' + ', '.join(MODELS))
    _rejects({'cam0.model': ['equidistant']}, r"cam0\.model: got \['equidistant'\]",
             r'expected one of equidistant')  # a list, not a traceback


def test_unknown_orientation():
    _rejects({'rig.orientation': 'front_back'}, r"rig\.orientation: got 'front_back'",
             r'expected one of left_right, top_bottom')


def _wrong_counts():
    for model, terms in sorted(CAMERAS.items()):
        for field, values in zip(('intrinsics', 'distortion'), terms):
            for count in sorted({max(len(values) - 1, 0), len(values) + 1} - {len(values)}):
                yield model, field, count


@pytest.mark.parametrize('model, field, count', list(_wrong_counts()))
def test_wrong_number_of_terms(model, field, count):
    expected = CAMERAS[model][0 if field == 'intrinsics' else 1]
    values = (expected + [0.125] * 5)[:count]
    changes = dict(_camera('cam1', model), **{f'cam1.{field}': values})
    _rejects(changes, rf'cam1\.{field}: got {count} values {re.escape(str(values))}',
             rf"model '{model}' expects {len(expected)}")


@pytest.mark.parametrize('key, value, allowed', [
    ('cam0.intrinsics', [30.0, 'abc', 47.5, 47.5], 'expected numbers'),
    ('cam1.distortion', ['k1', 0, 0, 0], 'expected numbers'),
    ('cam0.intrinsics', [math.nan, 30.0, 47.5, 47.5], 'expected finite numbers'),
    ('cam0.width', '96', r"cam0.width: got '96', expected integer >= 1 and <= 16384"),
    ('cam1.height', 96.5, 'cam1.height: got 96.5, expected integer >= 1 and <= 16384'),
    ('cam1.fov_deg', 'wide', r"cam1.fov_deg: got 'wide', expected number > 0 and <= 360"),
    ('rig.rotation', [1, 0, 0, 0, 'one', 0, 0, 0, 1], 'expected 9 numbers'),
    ('rig.rotation', IDENTITY[:8], 'expected 9 finite numbers'),
    ('rig.translation', 'left', 'expected 3 numbers'),
    ('rig.orientation', 5, 'expected a string'),
    ('erp.width', '32', r"erp.width: got '32', expected integer >= 8 and <= 16384"),
    ('erp.alpha_range_deg', ['min', 90], r'expected \[min, max\] in degrees'),
    ('erp.beta_range_deg', 90, r'expected \[min, max\] in degrees'),
    ('erp.alpha_range_deg', '45', r'expected \[min, max\] in degrees'),  # not (4, 5) deg
    ('erp.beta_range_deg', [True, 90], r'expected \[min, max\] in degrees'),
    ('cam0.width', 0, 'cam0.width: got 0, expected integer >= 1 and <= 16384'),
    ('cam1.height', -4, 'cam1.height: got -4, expected integer >= 1'),
    ('erp.width', 0, 'erp.width: got 0, expected integer >= 8 and <= 16384'),
    ('erp.height', -1, 'erp.height: got -1, expected integer >= 8'),
    ('cam0.fov_deg', 0.0, 'cam0.fov_deg: got 0.0, expected number > 0 and <= 360'),
    ('cam1.fov_deg', -10.0, 'cam1.fov_deg: got -10.0, expected number > 0'),
    ('cam0.fov_deg', 400.0, 'cam0.fov_deg: got 400.0, expected number > 0 and <= 360'),
])
def test_non_numeric_or_non_positive_values(key, value, allowed):
    _rejects({key: value}, rf'{re.escape(key)}: got {re.escape(repr(value))}', allowed)


def _perturbed(eps):
    rotation = rotation_from_euler_deg(1.0, -2.0, 3.0).ravel()
    rotation[4] += eps
    return [float(v) for v in rotation]


def test_rotation_within_tolerance_passes():
    rig = rig_from_params(_params({'rig.rotation': _perturbed(1e-8)}))
    np.testing.assert_array_equal(rig.rotation.ravel(), _perturbed(1e-8))


def test_rotation_not_orthonormal():
    rotation = list(IDENTITY)
    rotation[0] = 1.0001
    _rejects({'rig.rotation': rotation}, r'rig\.rotation: got \[1\.0001, 0\.0, 0\.0',
             r'orthonormal with det \+1', r'tolerance 1e-06')
    _rejects({'rig.rotation': _perturbed(1e-4)}, r'rig\.rotation: got ',
             re.escape(repr(_perturbed(1e-4)[4])))


def test_rotation_with_det_minus_one():
    reflection = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0]
    _rejects({'rig.rotation': reflection}, r'rig\.rotation: got \[1\.0, .*-1\.0\]',
             r'det = -1\.0', r'det \+1')


@pytest.mark.parametrize('translation, value', [
    ([0.0, 0.0, 0.0], r'\[0\.0, 0\.0, 0\.0\]'),
    ([math.inf, 0.0, 0.0], r'\[inf, 0\.0, 0\.0\]'),
    ([0.0, math.nan, 0.0], r'\[0\.0, nan, 0\.0\]'),
])
def test_zero_or_non_finite_baseline(translation, value):
    _rejects({'rig.translation': translation}, rf'rig\.translation: got {value}', 'finite')


def test_non_finite_baseline_on_the_rig_itself():
    rig = make_rig(fisheye_size=96, erp_size=(32, 24))
    with pytest.raises(ConfigError, match=r'rig\.translation: got \[nan, 0\.0, 0\.0\], '
                                          r'expected a finite, non-zero baseline'):
        Rig(orientation='left_right', rotation=np.eye(3), translation=[math.nan, 0.0, 0.0],
            cam0=rig.cam0, cam1=rig.cam1, erp=rig.erp)


def test_top_bottom_baseline_60_deg_off_vertical():
    off = math.radians(60.0)
    changes = {'rig.orientation': 'top_bottom', 'rig.rotation': IDENTITY,
               'rig.translation': _translation([math.sin(off), math.cos(off), 0.0])}
    _rejects(changes, r'rig\.translation: the baseline direction \[0\.866, 0\.5, 0\.0\]',
             r'60\.0 deg from top_bottom', r'below \(\+y\) cam0 within 30 deg')
    changes['rig.translation'] = _translation([math.sin(0.3), math.cos(0.3), 0.0])
    assert rig_from_params(_params(changes)).orientation == 'top_bottom'


def test_left_right_with_cam1_on_the_left():
    changes = {'rig.rotation': IDENTITY, 'rig.translation': [0.25, 0.0, 0.0]}
    _rejects(changes, r'rig\.translation: the baseline direction \[-1\.0, ',
             r'180\.0 deg from left_right', r'right of \(\+x\) cam0 within 30 deg')


def test_baseline_near_the_optical_axis_is_rejected():
    """cam1 20 deg off cam0's optical axis: the rect z axis would be ill-posed."""
    changes = {'rig.rotation': IDENTITY, 'rig.translation': _translation(
        [math.sin(math.radians(20.0)), 0.0, math.cos(math.radians(20.0))])}
    _rejects(changes, r'rig\.(translation|reference_direction)', r'\[0\.342, 0\.0, 0\.9397\]')


def test_rect_rotation_names_the_reference_direction_when_ill_posed():
    e_b = np.array([math.sin(math.radians(20.0)), 0.0, math.cos(math.radians(20.0))])
    with pytest.raises(ConfigError, match=r'lies 20\.0 deg from the baseline \[0\.342, 0\.0, '
                                          r'0\.9397\].*Set rig\.reference_direction'):
        rect_rotation(e_b, 'left_right')
    tilted = np.array([math.sin(math.radians(30.0)), 0.0, math.cos(math.radians(30.0))])
    rect = rect_rotation(tilted, 'left_right')
    np.testing.assert_allclose(rect @ tilted, [1.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize('orientation, axis', [('left_right', 0), ('top_bottom', 1)])
def test_reference_direction_resolves_a_baseline_along_the_optical_axis(orientation, axis):
    """Cameras looking along the baseline: the explicit reference becomes rect z."""
    reference = [0.0, -1.0, 0.0]
    changes = {'rig.orientation': orientation, 'rig.rotation': IDENTITY,
               'rig.translation': _translation([0.0, 0.0, 1.0]),
               'rig.reference_direction': reference}
    rig = rig_from_params(_params(changes))
    rect = rig.R_rect0
    np.testing.assert_allclose(rect @ rect.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rect) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(rect @ [0.0, 0.0, 1.0], np.eye(3)[axis], atol=1e-12)
    np.testing.assert_allclose(rect @ reference, [0.0, 0.0, 1.0], atol=1e-12)


def test_reference_direction_near_the_baseline():
    changes = {'rig.rotation': IDENTITY, 'rig.translation': _translation([0.0, 0.0, 1.0]),
               'rig.reference_direction': [0.1, 0.0, 1.0]}
    _rejects(changes, r'rig\.reference_direction: the rect z reference \[0\.0995, 0\.0, 0\.995\]',
             r'5\.7 deg', r'at least 25 deg')


@pytest.mark.parametrize('reference, value', [([0.0, 0.0, 0.0], r'\[0\.0, 0\.0, 0\.0\]'),
                                              ([1.0, 0.0], r'\[1\.0, 0\.0\]')])
def test_bad_reference_direction(reference, value):
    _rejects({'rig.reference_direction': reference}, rf'rig\.reference_direction: got {value}',
             r'expected 3 finite numbers')


@pytest.mark.parametrize('reference', [['a', 'b', 'c'], 5, [True, 0.0, 1.0]])
def test_non_numeric_reference_direction_names_the_key(reference):
    _rejects({'rig.reference_direction': reference}, r'rig\.reference_direction: got ',
             r'expected 3 numbers')


@pytest.mark.parametrize('key, value', [('cam0.width', True), ('erp.width', True),
                                        ('cam0.fov_deg', True), ('cam0.intrinsics', 5)])
def test_booleans_and_scalars_are_not_numbers_or_lists(key, value):
    _rejects({key: value}, rf'{key.split(".")[-1]}: got {value!r}')


def test_non_positive_focal_length_and_model_terms():
    _rejects({'cam0.intrinsics': [0.0, 30.0, 47.5, 47.5]},
             r'cam0\.intrinsics: got fx, fy = \(0\.0, 30\.0\), expected > 0')
    _rejects(dict(_camera('cam1', 'double_sphere'), **{'cam1.distortion': [-0.18, 1.5]}),
             r'cam1\.distortion: double_sphere \(xi, alpha\) = \(-0\.18, 1\.5\)',
             r'-1 <= xi <= 1 and 0 <= alpha < 1')
    _rejects(dict(_camera('cam0', 'unified'), **{'cam0.distortion': [-0.1]}),
             r'cam0\.distortion: unified xi = -0\.1, expected xi >= 0')


@pytest.mark.parametrize('key, value, limit', [
    ('erp.alpha_range_deg', [-100.0, 90.0], 90), ('erp.alpha_range_deg', [-90.0, 95.0], 90),
    ('erp.alpha_range_deg', [10.0, 10.0], 90), ('erp.alpha_range_deg', [30.0, -30.0], 90),
    ('erp.beta_range_deg', [-190.0, 180.0], 180), ('erp.beta_range_deg', [-180.0, 200.0], 180),
    ('erp.beta_range_deg', [45.0, 45.0], 180), ('erp.beta_range_deg', [60.0, -60.0], 180),
    ('erp.alpha_range_deg', [-math.inf, 90.0], 90),
])
def test_erp_ranges(key, value, limit):
    shown = ', '.join(f'{v:g}' for v in value)
    _rejects({key: value}, rf'{re.escape(key)}: got \[{re.escape(shown)}\]',
             rf'expected -{limit} <= min < max <= {limit}')


def test_erp_ranges_at_their_limits_pass():
    rig = rig_from_params(_params({'erp.alpha_range_deg': [-90, 90],
                                   'erp.beta_range_deg': [-180, 180]}))
    assert rig.erp.beta_range == (-math.pi, math.pi)
    assert rig.erp.alpha_range == (-math.pi / 2, math.pi / 2)


@pytest.mark.parametrize('key', ['rig.orientation', 'rig.rotation', 'rig.translation',
                                 'cam0.model', 'cam1.model', 'cam0.width', 'cam1.height',
                                 'erp.width', 'erp.height'])
def test_missing_required_key(key):
    _rejects({key: DELETE}, rf'^{re.escape(key)}: missing \(required parameter\)$')


def test_optional_keys_have_their_documented_defaults():
    rig = rig_from_params(_params({k: DELETE for k in (
        'rig.reference_direction', 'cam0.fov_deg', 'erp.alpha_range_deg', 'erp.beta_range_deg')}))
    assert rig.reference_direction is None
    assert rig.cam0.fov_deg == 180.0
    assert rig.erp.alpha_range == rig.erp.beta_range == (-math.pi / 2, math.pi / 2)
    _rejects({'cam0.intrinsics': DELETE}, r"cam0\.intrinsics: got 0 values \[\], model "
                                          r"'equidistant' expects 4")


def _write_yaml(path, document):
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def test_params_file_errors_name_the_file(tmp_path):
    missing = tmp_path / 'absent.yaml'
    with pytest.raises(ConfigError, match=rf'params file {re.escape(str(missing))}: cannot read '
                                          r'it \(No such file or directory\)'):
        load_params_file(missing)
    broken = tmp_path / 'broken.yaml'
    broken.write_text('disparity_node:\n  ros__parameters: [1, 2\n')
    with pytest.raises(ConfigError,
                       match=rf'params file {re.escape(str(broken))}: not valid YAML'):
        load_params_file(broken)
    other = _write_yaml(tmp_path / 'other.yaml', {'camera_node': {'ros__parameters': {'a': 1}}})
    with pytest.raises(ConfigError, match=rf"params file {re.escape(str(other))}: no "
                                          r"'disparity_node: ros__parameters:' section "
                                          r"\(found top-level keys \['camera_node'\]\)"):
        load_params_file(other)
    listing = _write_yaml(tmp_path / 'list.yaml', [1, 2])
    with pytest.raises(ConfigError, match=rf'params file {re.escape(str(listing))}: expected a '
                                          r'mapping of node names, got list'):
        load_params_file(listing)
    empty = tmp_path / 'empty.yaml'  # a section with no settings is not a missing one
    for text in ('disparity_node:\n  ros__parameters: {}\n',
                 'disparity_node:\n  ros__parameters:\n'):
        empty.write_text(text)
        assert load_params_file(empty) == {}


def test_load_rig_names_the_file_and_the_key(tmp_path):
    path = _write_yaml(tmp_path / 'bad_model.yaml', {'disparity_node': {
        'ros__parameters': rig_to_params(make_rig(fisheye_size=96, erp_size=(32, 24)))}})
    text = path.read_text().replace('model: equidistant', 'model: pinhole', 1)
    path.write_text(text)
    with pytest.raises(ConfigError, match=rf"^params file {re.escape(str(path))}: cam0\.model: "
                                          r"got 'pinhole', expected one of"):
        load_rig(path)
    with pytest.raises(ConfigError, match=r'^params file [^:]*absent\.yaml: cannot read it'):
        load_rig(tmp_path / 'absent.yaml')


@pytest.mark.parametrize('name, orientation, axis', [('left_right.yaml', 'left_right', 0),
                                                     ('top_bottom.yaml', 'top_bottom', 1)])
def test_shipped_configs_load(repo_root, name, orientation, axis):
    rig = load_rig(repo_root / 'config' / name)
    assert rig.orientation == orientation
    assert rig.baseline == pytest.approx(0.25)
    np.testing.assert_allclose(rig.baseline_direction, np.eye(3)[axis], atol=1e-12)
    np.testing.assert_allclose(rig.R_rect0, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rig.R_rect1, np.eye(3), atol=1e-12)
    assert (rig.erp.width, rig.erp.height) == (640, 640)
    for cam in (rig.cam0, rig.cam1):
        assert (cam.model, cam.width, cam.height) == ('equidistant', 1024, 1024)
        assert cam.fov_deg == 195.0
        assert cam.intrinsics == (296.0, 296.0, 511.5, 511.5)


@pytest.mark.parametrize('section', ['/**', 'disparity_node', '/disparity_node',
                                     '/ns/disparity_node'])
def test_params_sections(tmp_path, section):
    geometry = rig_to_params(make_rig(fisheye_size=96, erp_size=(32, 24)))
    path = _write_yaml(tmp_path / 'p.yaml', {section: {'ros__parameters': geometry},
                                             'camera_driver': {'ros__parameters': {'erp': 1}}})
    assert load_params_file(path) == flatten(geometry)
    assert load_rig(path).erp.width == 32


def test_node_section_overrides_the_wildcard(tmp_path):
    geometry = rig_to_params(make_rig(fisheye_size=96, erp_size=(32, 24)))
    path = _write_yaml(tmp_path / 'p.yaml', {
        '/ns/disparity_node': {'ros__parameters': {'erp': {'width': 48}}},
        '/**': {'ros__parameters': geometry}})
    rig = load_rig(path)
    assert (rig.erp.width, rig.erp.height) == (48, 24)


def _assert_same_rig(actual, expected):
    assert actual.orientation == expected.orientation
    np.testing.assert_array_equal(actual.rotation, expected.rotation)
    np.testing.assert_array_equal(actual.translation, expected.translation)
    assert actual.cam0 == expected.cam0 and actual.cam1 == expected.cam1
    assert actual.erp == expected.erp
    if expected.reference_direction is None:
        assert actual.reference_direction is None
    else:
        np.testing.assert_array_equal(actual.reference_direction, expected.reference_direction)


def _round_trip_rigs():
    yield make_rig(fisheye_size=96, erp_size=(32, 24), misalignment_deg=(0.7, -1.3, 2.1),
                   baseline_tilt_deg=4.0, distortion=(0.012, -0.004, 0.0008, -0.0001))
    yield make_rig(orientation='top_bottom', fisheye_size=80, fov_deg=210.0, erp_size=(20, 30))
    yield rig_from_params(_params(dict(
        _camera('cam1', 'double_sphere'), **{
            'rig.reference_direction': [0.0, 0.2, 1.0],
            'erp.alpha_range_deg': [-60.5, 75.25], 'erp.beta_range_deg': [-120.0, 150.0]})))


@pytest.mark.parametrize('rig', list(_round_trip_rigs()))
def test_params_round_trip(tmp_path, rig):
    _assert_same_rig(rig_from_params(rig_to_params(rig)), rig)
    _assert_same_rig(rig_from_params(flatten(rig_to_params(rig))), rig)
    _assert_same_rig(load_rig(write_params(rig, tmp_path / 'rig.yaml')), rig)


def test_write_params_keeps_extra_keys(tmp_path):
    rig = make_rig(fisheye_size=96, erp_size=(32, 24))
    extra = {'flow': {'backend': 'dis', 'iterations': 6}, 'topics.cam0': '/front/left/image_raw'}
    path = write_params(rig, tmp_path / 'rig.yaml', extra=extra)
    flat = load_params_file(path)
    assert flat['flow.backend'] == 'dis' and flat['flow.iterations'] == 6
    assert flat['topics.cam0'] == '/front/left/image_raw'
    _assert_same_rig(load_rig(path), rig)
    named = write_params(rig, tmp_path / 'named.yaml', node_name='stereo')
    assert list(yaml.safe_load(named.read_text())) == ['stereo']
    _assert_same_rig(rig_from_params(load_params_file(named, node_name='stereo')), rig)


@pytest.mark.parametrize('changes, message', [
    ({'erp.alpha_range_deg': DELETE, 'erp.alpha_range_deg.min': -80,
      'erp.alpha_range_deg.max': 80},  # a mapping where [min, max] belongs
     r'erp.alpha_range_deg.max: unknown parameter; the erp.\* keys are width, height, '
     r'alpha_range_deg, beta_range_deg'),
    ({'cam0.focal': 100.0}, r'cam0.focal: unknown parameter; the cam0.\* keys are model'),
    ({'rig.baseline': 0.2}, r'rig.baseline: unknown parameter; the rig.\* keys are '
                            r'orientation, rotation, translation, reference_direction'),
    ({'rig': [1, 2]}, r'rig: got \[1, 2\], expected a mapping of rig.\* keys'),
    ({'cam1': 5}, r'cam1: got 5, expected a mapping of cam1.\* keys'),
])
def test_keys_that_are_not_read_are_refused_not_ignored(changes, message):
    _rejects(changes, message)
