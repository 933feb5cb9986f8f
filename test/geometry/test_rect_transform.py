"""The rect frame as ROS tools take it: the quaternion of R_rect0.T and the
static_transform_publisher line that publishes it."""
import math

import numpy as np
import pytest

from sphstereo_ros.geometry.rig import (make_rig, quaternion_from_matrix, rect_quaternion,
                                        rotation_from_euler_deg, static_transform_command)


def matrix_of(x, y, z, w) -> np.ndarray:
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@pytest.mark.parametrize('euler', [(0, 0, 0), (5, -3, 2), (179, 0, 0), (0, 180, 0),
                                   (0, 0, -179.9), (90, 90, 0), (-120, 45, 170)])
def test_the_quaternion_gives_back_its_matrix(euler):
    rotation = rotation_from_euler_deg(*euler)
    q = quaternion_from_matrix(rotation)
    assert math.isclose(np.linalg.norm(q), 1.0, rel_tol=1e-12) and q[3] >= 0
    np.testing.assert_allclose(matrix_of(*q), rotation, atol=1e-12)


@pytest.mark.parametrize('orientation', ['left_right', 'top_bottom'])
def test_the_rect_frame_in_cam0_s_frame_turns_rect_rays_into_cam0_rays(orientation):
    rig = make_rig(orientation=orientation, fisheye_size=64, erp_size=(32, 32),
                   baseline_tilt_deg=7.0)
    turn = matrix_of(*rect_quaternion(rig))  # child (rect) in parent (cam0)
    rays = rig.erp.rays_in_rect().reshape(-1, 3)
    np.testing.assert_allclose(rays @ turn.T, rays @ rig.R_rect0, atol=1e-12)
    angle = math.degrees(2 * math.acos(rect_quaternion(rig)[3]))
    assert angle == pytest.approx(7.0, abs=1e-6)
    line = static_transform_command(rig, 'cam0_optical', 'cam0_optical_rect')
    words = line.split()
    assert words[:4] == ['ros2', 'run', 'tf2_ros', 'static_transform_publisher']
    given = {words[i][2:]: words[i + 1] for i in range(4, len(words), 2)}
    assert (given['frame-id'], given['child-frame-id']) == ('cam0_optical',
                                                            'cam0_optical_rect')
    assert [float(given[k]) for k in ('x', 'y', 'z')] == [0.0, 0.0, 0.0]
    np.testing.assert_allclose([float(given[k]) for k in ('qx', 'qy', 'qz', 'qw')],
                               rect_quaternion(rig), atol=1e-9)
