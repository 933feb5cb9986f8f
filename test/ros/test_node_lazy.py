"""disparity_node takes no images and computes nothing while no output has a
subscriber (as stereo_image_proc does), says so on /diagnostics at OK level, and starts
again within a second of a subscriber appearing. A separate process, so that its CPU
time is its own."""
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from stereo_msgs.msg import DisparityImage

from sphstereo_ros.ros import conversions
from test_node_process import client_of, running  # noqa: F401 (a fixture)
from test_node_support import RELIABLE, render, small_rig, wait_until, write_small_params

NAMESPACE = '/lazy'


def cpu_s(pid: int) -> float:
    """User and system CPU seconds of a process so far (/proc/PID/stat)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / 100.0  # utime, stime in clock ticks


def stream(client, images, seconds, rate_hz=10.0):
    """Publish pairs at ``rate_hz`` for ``seconds``."""
    messages = [conversions.numpy_to_image(image, 'rgb8', frame_id=f'cam{cam}_optical')
                for cam, image in enumerate(images)]
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        stamp = client.node.get_clock().now().to_msg()
        for publisher, msg in zip(client.images, messages):
            msg.header.stamp = stamp
            publisher.publish(msg)
        time.sleep(1.0 / rate_hz)


def statuses(diagnostics):
    return {s.name: s for array in diagnostics[-3:] for s in array.status
            if s.name.startswith('lazy/')}


def test_no_subscriber_no_work_and_a_subscriber_brings_outputs_within_a_second(tmp_path,
                                                                              client_of):
    rig = small_rig()
    path = write_small_params(tmp_path / 'params.yaml', rig, '/**/disparity_node')
    images = render(rig)
    client = client_of({}, namespace=NAMESPACE)
    diagnostics = []
    client.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append,
                                    RELIABLE)
    with running('disparity_node', ['--ros-args', '--params-file', str(path),
                                    '-r', f'__ns:={NAMESPACE}'], tmp_path) as node:
        wait_until(lambda: 'lazy/disparity_node: input pairs' in statuses(diagnostics),
                   timeout_s=60, what='the node started')
        stream(client, images, 1.0)  # discovery settles
        before = cpu_s(node.popen.pid)
        stream(client, images, 3.0)
        idle_cpu_s = cpu_s(node.popen.pid) - before
        found = statuses(diagnostics)
        for name in ('input pairs', 'disparity output', 'cameras'):
            status = found[f'lazy/disparity_node: {name}']
            assert ord(status.level) == 0 and status.message.startswith('Idle: no subscriber'),\
                (name, status.message)
        cameras = {kv.key: kv.value for kv in found['lazy/disparity_node: cameras'].values}
        assert cameras['Received cam0'] == cameras['Received cam1'] == '0'
        # a subscriber appears
        arrivals = []
        subscription = client.node.create_subscription(
            DisparityImage, 'disparity', lambda msg: arrivals.append(time.monotonic()),
            RELIABLE)
        wait_until(lambda: subscription.get_publisher_count() > 0, what='discovery')
        matched = time.monotonic()
        start = cpu_s(node.popen.pid)
        stream(client, images, 3.0)
        busy_cpu_s = cpu_s(node.popen.pid) - start
        assert arrivals, node.stderr
        assert arrivals[0] - matched < 1.0, arrivals[0] - matched
        assert idle_cpu_s < 0.3 and busy_cpu_s > 3 * max(idle_cpu_s, 0.05), (idle_cpu_s,
                                                                            busy_cpu_s)
        print(f'idle {idle_cpu_s:.2f} s CPU in 3 s, busy {busy_cpu_s:.2f} s; first output '
              f'{arrivals[0] - matched:.2f} s after discovery')
