"""managed_disparity_node through the real lifecycle services (change_state, get_state), in
its own process so that its CPU time is its own: nothing is published before activate,
the disparity is the pipeline's while active, and after deactivate it is idle (no image
taken, no message, CPU time flat); cleanup frees it and configure builds it again."""
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from stereo_msgs.msg import DisparityImage

from test_node_lazy import cpu_s, stream
from test_node_process import client_of, running  # noqa: F401 (a fixture)
from test_node_support import (RELIABLE, disparity_pixels, expected_image, pipeline_of,
                               render, small_rig, wait_until, write_small_params)

NAMESPACE = '/managed'


def call(client, kind, service, request, timeout_s=30.0):
    """A request to the node's real service; the response."""
    proxy = client.node.create_client(kind, f'{NAMESPACE}/disparity_node/{service}')
    assert proxy.wait_for_service(timeout_sec=timeout_s), service
    future = proxy.call_async(request)
    wait_until(future.done, timeout_s, f'{service} answered')
    client.node.destroy_client(proxy)
    return future.result()


def state(client) -> str:
    return call(client, GetState, 'get_state', GetState.Request()).current_state.label


def transition(client, transition_id) -> bool:
    return call(client, ChangeState, 'change_state',
                ChangeState.Request(transition=Transition(id=transition_id))).success


def lifecycle_value(diagnostics):
    for array in reversed(diagnostics[-3:]):
        for status in array.status:
            for kv in status.values:
                if kv.key == 'Lifecycle state':
                    return kv.value, status.message
    return None, None


def test_the_managed_node_works_only_while_active(tmp_path, client_of):
    rig = small_rig()
    path = write_small_params(tmp_path / 'params.yaml', rig, '/**')
    images = render(rig)
    client = client_of({'disparity': DisparityImage}, namespace=NAMESPACE)
    diagnostics = []
    client.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append,
                                    RELIABLE)
    with running('managed_disparity_node', ['--ros-args', '--params-file', str(path),
                                            '-r', f'__ns:={NAMESPACE}'], tmp_path) as node:
        assert state(client) == 'unconfigured'
        stream(client, images, 1.0)
        assert client.messages('disparity') == {} and diagnostics == []  # nothing built
        # parameters are set before configure; one the pipeline refuses fails configure
        parameters = AsyncParameterClient(client.node, f'{NAMESPACE}/disparity_node')
        assert parameters.wait_for_services(timeout_sec=10.0)
        for width, ok in ((8, False), (96, True)):
            future = parameters.set_parameters([Parameter('erp.width', value=width)])
            wait_until(future.done, 10, 'set_parameters answered')
            assert future.result().results[0].successful
            assert transition(client, Transition.TRANSITION_CONFIGURE) is ok
        assert 'configure failed: ' in node.stderr and 'erp.width' in node.stderr
        assert state(client) == 'inactive'
        stream(client, images, 1.5)
        assert client.messages('disparity') == {}  # configured, not active: no output
        wait_until(lambda: lifecycle_value(diagnostics)[0] == 'inactive', 10,
                   'diagnostics of the inactive state')
        assert 'Idle: not active (lifecycle)' in lifecycle_value(diagnostics)[1]
        assert transition(client, Transition.TRANSITION_ACTIVATE)
        assert state(client) == 'active'
        wait_until(lambda: client.subscriptions[0].get_publisher_count() > 0, 10, 'discovery')
        stream(client, images, 1.5)
        got = client.messages('disparity')
        assert got, node.stderr
        expected = expected_image(pipeline_of(path)(*images))
        np.testing.assert_array_equal(disparity_pixels(next(iter(got.values()))), expected)
        wait_until(lambda: lifecycle_value(diagnostics)[0] == 'active', 10, 'active diagnostics')
        assert transition(client, Transition.TRANSITION_DEACTIVATE)
        assert state(client) == 'inactive'
        stream(client, images, 0.5)  # a frame in flight settles
        count = len(client.messages('disparity'))
        before = cpu_s(node.popen.pid)
        stream(client, images, 3.0)
        idle_cpu_s = cpu_s(node.popen.pid) - before
        assert len(client.messages('disparity')) == count  # not one message more
        assert idle_cpu_s < 0.3, idle_cpu_s  # flat: no image taken, nothing computed
        assert transition(client, Transition.TRANSITION_CLEANUP)
        assert state(client) == 'unconfigured'
        assert transition(client, Transition.TRANSITION_CONFIGURE)  # built again
        assert transition(client, Transition.TRANSITION_ACTIVATE)
        start = len(client.messages('disparity'))
        wait_until(lambda: client.subscriptions[0].get_publisher_count() > 0, 10, 'discovery')
        stream(client, images, 1.5)
        assert len(client.messages('disparity')) > start, node.stderr
        assert transition(client, Transition.TRANSITION_ACTIVE_SHUTDOWN)
        assert state(client) == 'finalized'
        assert 'Traceback' not in node.stderr
