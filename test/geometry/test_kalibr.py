"""Kalibr ``camchain.yaml`` import (kalibr.py) against hand-written package parameters.

The camchain texts follow Kalibr's documented layout: per camera
``camera_model``, ``intrinsics``, ``distortion_model``, ``distortion_coeffs``,
``resolution``, ``rostopic``, ``cam_overlaps`` and, for cam1, ``T_cn_cnm1``
(cam0 -> cam1, i.e. ``T_cam1_cam0`` of docs/conventions.md).
"""
import re

import numpy as np
import pytest
import yaml

from sphstereo_ros.config import load_rig, rig_from_params
from sphstereo_ros.geometry import erp
from sphstereo_ros.geometry.kalibr import guess_orientation, params_from_camchain, read_camchain
from sphstereo_ros.geometry.rig import ConfigError, rotation_from_euler_deg

FOV_DEG = 160.0  # narrower than the ERP grid, so every map has invalid pixels
ERP_SIZE = (40, 36)
ROTATION = rotation_from_euler_deg(0.6, -1.1, 0.8)
CAM1_CENTRES = {'left_right': [0.12, 0.004, -0.002], 'top_bottom': [0.003, 0.15, 0.001]}
#: Kalibr (camera_model, intrinsics, distortion_model, distortion_coeffs) -> package
#: (model, intrinsics, distortion), written out by hand for each case.
CASES = {
    'pinhole-equi': (('pinhole', [40.0, 40.2, 63.5, 63.1], 'equidistant',
                      [0.012, -0.004, 0.0008, -0.0001]),
                     ('equidistant', [40.0, 40.2, 63.5, 63.1], [0.012, -0.004, 0.0008, -0.0001])),
    'ds-none': (('ds', [-0.18, 0.59, 38.0, 38.1, 63.5, 63.2], 'none', []),
                ('double_sphere', [38.0, 38.1, 63.5, 63.2], [-0.18, 0.59])),
    'omni-none': (('omni', [0.9, 55.0, 55.1, 63.5, 63.4], 'none', []),
                  ('unified', [55.0, 55.1, 63.5, 63.4], [0.9])),
}


def _numbers(values):
    return '[' + ', '.join(repr(float(v)) for v in values) + ']'


def _translation(orientation):
    return -ROTATION @ np.asarray(CAM1_CENTRES[orientation])


def _kalibr_camera(name, kalibr, overlap, transform=None):
    model, intrinsics, distortion_model, coeffs = kalibr
    lines = [f'{name}:']
    if transform is not None:
        lines += ['  T_cn_cnm1:'] + [f'  - {_numbers(row)}' for row in transform]
    lines += [f'  cam_overlaps: [{overlap}]', f'  camera_model: {model}',
              f'  distortion_coeffs: {_numbers(coeffs)}',
              f'  distortion_model: {distortion_model}',
              f'  intrinsics: {_numbers(intrinsics)}', '  resolution: [128, 128]',
              f'  rostopic: /{name}/image_raw']
    return lines


def camchain_text(case, orientation, transform=None, cam1=None):
    """A camchain.yaml text for ``CASES[case]`` (both cameras alike unless ``cam1``)."""
    if transform is None:
        transform = np.eye(4)
        transform[:3, :3], transform[:3, 3] = ROTATION, _translation(orientation)
    kalibr = CASES[case][0]
    lines = _kalibr_camera('cam0', kalibr, 1)
    lines += _kalibr_camera('cam1', cam1 or kalibr, 0, transform)
    return '\n'.join(lines) + '\n'


def package_text(case, orientation):
    """The same rig as hand-written package parameters (config/*.yaml form)."""
    model, intrinsics, distortion = CASES[case][1]
    cam = [f'      model: {model}', '      width: 128', '      height: 128',
           f'      intrinsics: {_numbers(intrinsics)}',
           f'      distortion: {_numbers(distortion)}',
           f'      fov_deg: {FOV_DEG}']
    lines = ['disparity_node:', '  ros__parameters:', '    rig:',
             f'      orientation: {orientation}',
             f'      rotation: {_numbers(ROTATION.ravel())}',
             f'      translation: {_numbers(_translation(orientation))}',
             '    cam0:', *cam, '    cam1:', *cam, '    erp:',
             f'      width: {ERP_SIZE[0]}', f'      height: {ERP_SIZE[1]}',
             '      alpha_range_deg: [-90.0, 90.0]', '      beta_range_deg: [-90.0, 90.0]']
    return '\n'.join(lines) + '\n'


def _import(text, **kwargs):
    return rig_from_params(params_from_camchain(yaml.safe_load(text), **kwargs))


@pytest.mark.parametrize('orientation', ['left_right', 'top_bottom'])
@pytest.mark.parametrize('case', sorted(CASES))
def test_import_gives_the_maps_of_the_hand_written_params(tmp_path, case, orientation):
    path = tmp_path / 'camchain.yaml'
    path.write_text(camchain_text(case, orientation))
    imported = rig_from_params(params_from_camchain(read_camchain(path), fov_deg=FOV_DEG,
                                                    erp_size=ERP_SIZE))
    (tmp_path / 'params.yaml').write_text(package_text(case, orientation))
    expected = load_rig(tmp_path / 'params.yaml')
    assert imported.orientation == expected.orientation == orientation
    assert imported.cam0 == expected.cam0 and imported.cam1 == expected.cam1
    got, want = erp.build_maps(imported), erp.build_maps(expected)
    assert want.valid.any() and not want.valid.all()
    for name in ('map0', 'map1', 'valid0', 'valid1'):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)


def test_orientation_can_be_given_explicitly():
    text = camchain_text('pinhole-equi', 'left_right')
    assert _import(text, orientation='left_right').orientation == 'left_right'
    centre = np.asarray(CAM1_CENTRES['left_right'])
    shown = re.escape(str(np.round(centre / np.linalg.norm(centre), 4).tolist()))
    with pytest.raises(ConfigError, match=rf'rig\.translation: the baseline direction {shown} '
                                          r'\(cam1 seen from cam0\) is 88\.1 deg from top_bottom'):
        _import(text, orientation='top_bottom')


def test_fov_and_erp_options_reach_the_params():
    params = params_from_camchain(yaml.safe_load(camchain_text('ds-none', 'top_bottom')),
                                  fov_deg=(170.0, 185.0), erp_size=(50, 30),
                                  alpha_range_deg=(-80, 80), beta_range_deg=(-100, 120))
    assert (params['cam0']['fov_deg'], params['cam1']['fov_deg']) == (170.0, 185.0)
    assert params['erp'] == {'width': 50, 'height': 30, 'alpha_range_deg': [-80.0, 80.0],
                             'beta_range_deg': [-100.0, 120.0]}
    assert params['cam0']['width'] == params['cam0']['height'] == 128


@pytest.mark.parametrize('centre, orientation', [([0.2, 0.05, 0.01], 'left_right'),
                                                 ([0.05, 0.2, -0.01], 'top_bottom')])
def test_guess_orientation(centre, orientation):
    assert guess_orientation(np.array(centre)) == orientation


def test_guess_orientation_rejects_cam1_left_of_cam0():
    with pytest.raises(ConfigError, match=r'cam1\.T_cn_cnm1: cam1 sits at \[-1\.0, 0\.0, 0\.0\] '
                                          r'from cam0, 90 deg from both .*swap cam0 and cam1'):
        guess_orientation(np.array([-0.2, 0.0, 0.0]))


def test_radtan_with_zero_coefficients_is_no_distortion():
    kalibr = ('omni', [0.9, 55.0, 55.1, 63.5, 63.4], 'radtan', [0.0, 0.0, 0.0, 0.0])
    rig = _import(camchain_text('omni-none', 'left_right', cam1=kalibr))
    assert rig.cam1 == rig.cam0
    assert rig.cam1.model == 'unified' and rig.cam1.distortion == (0.9,)


@pytest.mark.parametrize('kalibr, message', [
    (('pinhole', [40.0, 40.2, 63.5, 63.1], 'radtan', [-0.28, 0.07, 0.0002, 0.0001]),
     r'cam1\.camera_model/distortion_model: got pinhole/radtan, '
     r'supported: pinhole/equidistant, ds/none, omni/none'),
    (('eucm', [0.6, 1.1, 40.0, 40.2, 63.5, 63.1], 'none', []),
     r'cam1\.camera_model/distortion_model: got eucm/none, supported: '),
    (('omni', [0.9, 55.0, 55.1, 63.5, 63.4], 'equidistant', [0.01, 0.0, 0.0, 0.0]),
     r'cam1\.camera_model/distortion_model: got omni/equidistant'),
    (('ds', [-0.18, 38.0, 38.1, 63.5, 63.2], 'none', []),
     r'cam1\.intrinsics: got 5 values \[-0\.18, 38\.0, 38\.1, 63\.5, 63\.2\], Kalibr ds has 6'),
    (('omni', [55.0, 55.1, 63.5, 63.4], 'none', []),
     r'cam1\.intrinsics: got 4 values \[55\.0, 55\.1, 63\.5, 63\.4\], Kalibr omni has 5'),
    (('pinhole', [0.1, 40.0, 40.2, 63.5, 63.1], 'equidistant', [0.0] * 4),
     r'cam1\.intrinsics: got 5 values .*Kalibr pinhole has 4'),
])
def test_unsupported_or_malformed_cameras(kalibr, message):
    with pytest.raises(ConfigError, match=message):
        _import(camchain_text('pinhole-equi', 'left_right', cam1=kalibr))


def test_wrong_number_of_equidistant_coefficients():
    kalibr = ('pinhole', [40.0, 40.2, 63.5, 63.1], 'equidistant', [0.01, 0.0, 0.0])
    with pytest.raises(ConfigError, match=r"cam1\.distortion: got 3 values \[0\.01, 0\.0, 0\.0\], "
                                          r"model 'equidistant' expects 4"):
        _import(camchain_text('pinhole-equi', 'left_right', cam1=kalibr))


def test_missing_resolution():
    document = yaml.safe_load(camchain_text('pinhole-equi', 'left_right'))
    del document['cam0']['resolution']
    with pytest.raises(ConfigError,
                       match=r'cam0\.resolution: got \[\], expected \[width, height\]'):
        params_from_camchain(document)


def test_missing_transform():
    document = yaml.safe_load(camchain_text('pinhole-equi', 'left_right'))
    del document['cam1']['T_cn_cnm1']
    with pytest.raises(ConfigError, match=r'cam1\.T_cn_cnm1: missing'):
        params_from_camchain(document)


def _transform(orientation='left_right'):
    transform = np.eye(4)
    transform[:3, :3], transform[:3, 3] = ROTATION, _translation(orientation)
    return transform


def test_non_homogeneous_transform():
    transform = _transform()
    transform[3] = [0.0, 0.0, 0.0, 2.0]
    with pytest.raises(ConfigError, match=r'cam1\.T_cn_cnm1: expected a 4 x 4 homogeneous '
                                          r'transform, got \[\[.*\[0\.0, 0\.0, 0\.0, 2\.0\]\]'):
        _import(camchain_text('pinhole-equi', 'left_right', transform=transform))
    with pytest.raises(ConfigError, match=r'cam1\.T_cn_cnm1: expected a 4 x 4 homogeneous'):
        _import(camchain_text('pinhole-equi', 'left_right', transform=transform[:3]))
    document = yaml.safe_load(camchain_text('pinhole-equi', 'left_right'))
    document['cam1']['T_cn_cnm1'][2][1] = 'zero'
    with pytest.raises(ConfigError, match=r'cam1\.T_cn_cnm1: got .*zero.*expected a 4 x 4 matrix of numbers'):
        params_from_camchain(document)


def test_transform_with_a_bad_rotation():
    transform = _transform()
    transform[:3, :3] = np.diag([1.0, 1.0, -1.0])
    with pytest.raises(ConfigError, match=r'rig\.rotation: got \[1\.0, .*det = -1\.0'):
        _import(camchain_text('pinhole-equi', 'left_right', transform=transform))


def test_camchain_file_errors_name_the_file(tmp_path):
    single = tmp_path / 'single.yaml'
    single.write_text('\n'.join(_kalibr_camera('cam0', CASES['ds-none'][0], 1)) + '\n')
    with pytest.raises(ConfigError, match=rf'kalibr file {re.escape(str(single))}: expected '
                                          r'top-level keys cam0 and cam1'):
        read_camchain(single)
    broken = tmp_path / 'broken.yaml'
    broken.write_text('cam0:\n  intrinsics: [1, 2\n')
    with pytest.raises(ConfigError,
                       match=rf'kalibr file {re.escape(str(broken))}: not valid YAML'):
        read_camchain(broken)
    missing = tmp_path / 'absent.yaml'
    with pytest.raises(ConfigError, match=rf'kalibr file {re.escape(str(missing))}: cannot read'):
        read_camchain(missing)
