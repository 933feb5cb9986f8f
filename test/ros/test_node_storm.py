"""A storm of live changes through the real SetParameters service while frames flow, the
node in its own process: valid, invalid, not-set, read-only and output-switching requests
mixed (some hundreds, a few seconds). The node lives, every output is whole, and each
refusal names its parameter and reason (docs/node.md, "Live tuning")."""
import itertools
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image

from sphstereo_ros.ros import conversions
from test_node_process import client_of, running  # noqa: F401 (a fixture)
from test_node_support import (RELIABLE, pipeline_of, render, small_rig, wait_until,
                               write_small_params)

NAMESPACE = '/storm'
REQUESTS = 240


def _message(name, value):
    if value is None:  # NOT_SET: rclpy would take it as deleting the parameter
        return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_NOT_SET))
    return Parameter(name, value=value).to_parameter_msg()


#: (parameters, expected success, words the refusal must hold), in turn.
REQUESTS_CYCLE = (
    ({'publish_points': True, 'publish_range': False}, True, None),
    ({'publish_points': True, 'publish_range': False}, True, None),  # the same twice
    ({'publish_points': False, 'publish_range': True}, True, None),
    ({'eacs.consistency_px': 2.5}, True, None),
    ({'erp.width': 5}, False, 'parameter erp.width: got 5, expected integer >= 8'),
    ({'stale_s': None}, False, 'parameter stale_s: got no value (not set)'),
    ({'delta_d': None}, False, 'parameter delta_d: got no value (not set)'),
    ({'eacs.consistency_px': -1.0}, False, 'parameter eacs.consistency_px: got -1.0'),
    ({'publish_range': 'yes'}, False, "parameter publish_range: got 'yes', expected true"),
    ({'depth.min_range_m': 0.1}, False, 'depth.min_range_m: got 0.1, expected 0 (no limit) '
     'or more than the baseline'),
    ({'queue_size': 7}, False, 'read-only'),
    ({'eacs.consistency_px': 3.0, 'publish_erp': True}, True, None),
)


def test_a_storm_of_changes_while_frames_flow(tmp_path, client_of):
    rig = small_rig()
    path = write_small_params(tmp_path / 'params.yaml', rig, '/**/disparity_node',
                              publish_range=True, publish_erp=True)
    images = render(rig)
    expected = pipeline_of(path)(*images).erp1
    messages = [conversions.numpy_to_image(image, 'rgb8', frame_id=f'cam{cam}_optical')
                for cam, image in enumerate(images)]
    # only cam1's ERP image subscribed, as when a publisher in use was once destroyed
    client = client_of({'cam1/image_erp': Image}, namespace=NAMESPACE)
    diagnostics = []
    client.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append,
                                    RELIABLE)
    service = client.node.create_client(SetParameters,
                                        f'{NAMESPACE}/disparity_node/set_parameters')
    atomic = client.node.create_client(SetParametersAtomically,
                                       f'{NAMESPACE}/disparity_node/set_parameters_atomically')
    stop, sent = threading.Event(), []

    def stream():
        while not stop.is_set():
            stamp = client.node.get_clock().now().to_msg()
            for msg, publisher in zip(messages, client.images):
                msg.header.stamp = stamp
                publisher.publish(msg)
            sent.append(stamp)
            time.sleep(0.05)

    with running('disparity_node', ['--ros-args', '--params-file', str(path),
                                    '-r', f'__ns:={NAMESPACE}'], tmp_path) as node:
        wait_until(lambda: service.service_is_ready() and atomic.service_is_ready() and
                   client.images[0].get_subscription_count() > 0, timeout_s=60.0,
                   what='the node')
        sender = threading.Thread(target=stream, daemon=True)
        sender.start()
        try:
            wait_until(lambda: client.messages('cam1/image_erp'), timeout_s=30.0,
                       what='the first ERP image')
            refused = 0
            for index, (changes, ok, words) in zip(range(REQUESTS),
                                                   itertools.cycle(REQUESTS_CYCLE)):
                parameters = [_message(n, v) for n, v in changes.items()]
                if len(parameters) > 1 and index % 2:  # both services
                    future = atomic.call_async(SetParametersAtomically.Request(
                        parameters=parameters))
                    wait_until(future.done, timeout_s=30.0, what=f'request {index}')
                    results = [future.result().result]
                else:
                    future = service.call_async(SetParameters.Request(parameters=parameters))
                    wait_until(future.done, timeout_s=30.0, what=f'request {index}')
                    results = future.result().results
                for result in results:
                    assert result.successful == ok, (index, changes, result.reason)
                    if not ok:
                        refused += 1
                        assert words in result.reason, (index, changes, result.reason)
                assert node.popen.poll() is None, node.stderr
            count = len(client.messages('cam1/image_erp'))
            wait_until(lambda: len(client.messages('cam1/image_erp')) > count + 3,
                       timeout_s=10.0, what='ERP images after the storm')
        finally:
            stop.set()
            sender.join(2.0)
        assert refused >= REQUESTS // 2
        assert node.popen.poll() is None and 'Traceback' not in node.stderr, node.stderr
        # every output whole: the rectified cam1 image of the pair sent, each time
        received = client.messages('cam1/image_erp')
        assert len(received) > 10
        for msg in received.values():
            assert (msg.width, msg.height, msg.encoding) == (96, 96, 'rgb8')
            np.testing.assert_array_equal(conversions.image_to_numpy(msg), expected)
        # no frame lost to a destroyed publisher
        wait_until(lambda: diagnostics, timeout_s=5.0, what='diagnostics')
        for array in diagnostics[-3:]:
            for status in array.status:
                keys = {kv.key for kv in status.values}
                assert 'Rejected: pipeline error' not in keys, status
