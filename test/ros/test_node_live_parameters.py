"""Setting disparity_node's parameters while it runs, through the real SetParameters
service, with the node in its own process: a frame change, a rebuild change, a rebuild
that fails, a value out of range and a read-only parameter (docs/node.md, "Live tuning")."""
import math
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from stereo_msgs.msg import DisparityImage

from sphstereo_ros import schema
from sphstereo_ros.params import ConfigError
from sphstereo_ros.ros import conversions
from test_node_process import client_of, running  # noqa: F401 (a fixture)
from test_node_support import (RELIABLE, disparity_pixels, render, small_rig, wait_until,
                               write_small_params)

NAMESPACE = '/tune'


def set_parameter(client, service, name, value):
    """The SetParametersResult of setting one parameter through the service."""
    request = SetParameters.Request(parameters=[Parameter(name, value=value)
                                                .to_parameter_msg()])
    future = service.call_async(request)
    wait_until(future.done, timeout_s=30.0, what=f'the answer to setting {name}')
    return future.result().results[0]


def generation_of(diagnostics):
    for array in reversed(diagnostics):
        for status in array.status:
            if status.name == 'tune/disparity_node: disparity output':
                return int({kv.key: kv.value for kv in status.values}
                           ['Configuration generation'])
    return None


def test_parameters_set_through_the_service_while_the_node_runs(tmp_path, client_of):
    rig = small_rig()
    path = write_small_params(tmp_path / 'params.yaml', rig, '/**/disparity_node')
    images = render(rig)
    messages = [conversions.numpy_to_image(image, 'rgb8', frame_id=f'cam{cam}_optical')
                for cam, image in enumerate(images)]
    client = client_of({'disparity': DisparityImage}, namespace=NAMESPACE)
    diagnostics = []
    client.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append,
                                    RELIABLE)
    service = client.node.create_client(SetParameters,
                                        f'{NAMESPACE}/disparity_node/set_parameters')

    def output():
        """Send pairs until one comes out (the first ones may find the node still idle,
        before it has seen the subscriber) and return its disparity."""
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            stamp = client.node.get_clock().now().to_msg()
            key = stamp.sec * 10 ** 9 + stamp.nanosec
            for msg, publisher in zip(messages, client.images):
                msg.header.stamp = stamp
                publisher.publish(msg)
            try:
                wait_until(lambda: key in client.messages('disparity'), timeout_s=2.0)
            except AssertionError:
                continue
            return client.messages('disparity')[key]
        raise AssertionError('no disparity for 30 s')

    with running('disparity_node', ['--ros-args', '--params-file', str(path),
                                    '-r', f'__ns:={NAMESPACE}'], tmp_path) as node:
        wait_until(lambda: service.service_is_ready() and client.images[0]
                   .get_subscription_count() > 0, timeout_s=60.0, what='the node')
        first = output()
        assert (first.image.width, first.max_disparity) == (96, 96.0)
        # frame: from the next frame on
        result = set_parameter(client, service, 'depth.min_range_m', 1.0)
        assert result.successful, result.reason
        msg = output()
        assert msg.max_disparity == pytest.approx(math.asin(0.25) * 96 / math.pi, rel=1e-6)
        wait_until(lambda: generation_of(diagnostics) == 1, timeout_s=10.0,
                   what='generation 1 on /diagnostics')
        # rebuild: a new grid, built while the old pipeline goes on
        result = set_parameter(client, service, 'erp.width', 80)
        assert result.successful, result.reason
        assert output().image.width == 80
        # a rebuild that fails: SGBM's search needs a longer epipolar line than 80 px
        result = set_parameter(client, service, 'flow.sgbm.num_disparities', 96)
        assert result.successful, result.reason  # stored: the backend is still dis
        result = set_parameter(client, service, 'flow.backend', 'sgbm')
        assert not result.successful
        assert result.reason.startswith("erp.width x erp.height: 80 x 96 is too small for "
                                        "flow backend 'sgbm' as set"), result.reason
        # a value out of range: the start-up text
        result = set_parameter(client, service, 'erp.width', 5)
        with pytest.raises(ConfigError) as expected:
            schema.spec('erp.width').check(5)
        assert not result.successful and result.reason == str(expected.value)
        # read-only: the node's interface
        result = set_parameter(client, service, 'queue_size', 7)
        assert not result.successful and 'read-only' in result.reason, result.reason
        # the running configuration is the last good one
        msg = output()
        assert msg.image.width == 80 and disparity_pixels(msg).shape == (96, 80)
        # three changes were taken (the SGBM option stored for later is one), and the
        # outputs say which configuration they came from
        wait_until(lambda: generation_of(diagnostics) == 3, timeout_s=10.0,
                   what='generation 3 on /diagnostics')
        assert node.popen.poll() is None, node.stderr
