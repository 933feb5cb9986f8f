"""Ctrl-C while the worker is inside a long flow computation (RAFT on the CPU): the
disparity_node process still exits with 0 within a second or two, without a traceback
or an abort from tearing down the interpreter under a running torch thread."""
import time

import numpy as np
from stereo_msgs.msg import DisparityImage

from sphstereo_ros import config
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.ros import conversions
from sphstereo_ros.ros.sync import stamp_to_ns
from test_node_process import START_S, STOP_S, client_of, running  # noqa: F401 (fixture)
from test_node_support import render, wait_until


def test_sigint_during_a_raft_frame_exits_zero(tmp_path, client_of, raft_small_weights):
    # ERP 512 x 512 and 32 iterations: RAFT-small forward and backward take several
    # seconds on 2 cores, so the worker is still inside the frame a second after a SIGINT
    # sent 0.2 s after the pair.
    rig = make_rig(fisheye_size=384, erp_size=(512, 512))
    params_file = config.write_params(rig, tmp_path / 'raft.yaml', extra={
        'flow': {'backend': 'raft_small', 'raft': {'checkpoint': str(raft_small_weights),
                                                   'iterations': 32}},
        'image_reliability': 'reliable'})
    client = client_of({'disparity': DisparityImage})
    image0, image1 = render(rig)

    def send():
        stamp = client.node.get_clock().now().to_msg()
        for cam, image in enumerate((image0, image1)):
            msg = conversions.numpy_to_image(image, 'rgb8', frame_id='cam0_optical')
            msg.header.stamp = stamp
            client.images[cam].publish(msg)
        return stamp_to_ns(stamp)

    with running('disparity_node', ['--ros-args', '--params-file', str(params_file)],
                 tmp_path) as node:
        wait_until(lambda: all(p.get_subscription_count() > 0 for p in client.images),
                   START_S, f'discovery; node stderr:\n{node.stderr}')
        first = send()
        wait_until(lambda: first in client.messages('disparity'), START_S,
                   f'the first disparity; node stderr:\n{node.stderr}')
        assert np.isfinite(np.frombuffer(bytes(client.messages('disparity')[first].image.data),
                                         np.float32)).any()
        send()
        time.sleep(0.2)
        start = time.monotonic()
        code = node.interrupt()
        elapsed = time.monotonic() - start
        assert code == 0, f'exit code {code}; stderr:\n{node.stderr}'
        assert elapsed < STOP_S
        assert 'Traceback' not in node.stderr and 'terminate called' not in node.stderr
        assert 'still computing a frame' in node.stderr  # the case this test is about


def test_an_exception_counts_as_shutdown_only_if_the_context_goes_down_soon():
    import threading

    import rclpy

    from sphstereo_ros.ros.spin import shutting_down
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        start = time.monotonic()
        # A real error: raised after the grace.
        assert shutting_down(grace_s=0.2, context=context) is False
        assert time.monotonic() - start >= 0.2
        threading.Timer(0.05, context.shutdown).start()  # as rclpy's SIGINT thread does
        assert shutting_down(grace_s=2.0, context=context) is True
    finally:
        context.try_shutdown()
