"""disparity_node and sim_node as separate processes, started through their installed
console scripts (where ``ros2 run`` finds them) with the Fast DDS large-images profile.

The test process talks to them over real DDS from its own rclpy context; every wait is
bounded and every process is killed in ``finally`` if it is still running.
"""
import os
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Image
from stereo_msgs.msg import DisparityImage

from sphstereo_ros import params
from sphstereo_ros.geometry.rig import make_rig
from sphstereo_ros.ros import conversions
from sphstereo_ros.ros.sync import stamp_to_ns
from test_node_support import (RELIABLE, disparity_pixels, expected_image, pipeline_of,
                               render, small_rig, wait_until, write_small_params)

PROFILE = Path(__file__).resolve().parents[2] / 'config' / 'fastdds_large_images.xml'
START_S = 60.0   # a process's start-up (imports, maps, rendering) and discovery
STOP_S = 5.0     # SIGINT to exit


def console_script(name):
    """The installed executable ``name`` in <prefix>/lib/sphstereo_ros (``ros2 run``'s place)."""
    path = Path(sys.prefix) / 'lib' / 'sphstereo_ros' / name
    assert os.access(path, os.X_OK), f'{path} is missing; run scripts/bootstrap.sh'
    return path


def dds_env():
    """This environment plus the large-images profile under both variable names
    (Fast DDS 2.14 of Jazzy reads FASTRTPS_..., Fast DDS 3 FASTDDS_...)."""
    return dict(os.environ, RMW_IMPLEMENTATION='rmw_fastrtps_cpp',
                FASTRTPS_DEFAULT_PROFILES_FILE=str(PROFILE),
                FASTDDS_DEFAULT_PROFILES_FILE=str(PROFILE))


class Process:
    """A console script running with its stdout and stderr in files under ``folder``."""

    def __init__(self, name, args, folder):
        self.name, self.err_path = name, Path(folder) / f'{name}.stderr'
        with open(Path(folder) / f'{name}.stdout', 'wb') as out, \
                open(self.err_path, 'wb') as err:
            self.popen = subprocess.Popen([str(console_script(name)), *args], env=dds_env(),
                                          stdin=subprocess.DEVNULL, stdout=out, stderr=err)

    @property
    def stderr(self):
        return self.err_path.read_text(errors='replace')

    def interrupt(self):
        """SIGINT (Ctrl-C); returns the exit code, failing if it takes over STOP_S."""
        assert self.popen.poll() is None, f'{self.name} ended early:\n{self.stderr}'
        self.popen.send_signal(signal.SIGINT)
        try:
            return self.popen.wait(timeout=STOP_S)
        except subprocess.TimeoutExpired:
            raise AssertionError(f'{self.name} still running {STOP_S} s after SIGINT') from None

    def kill(self):
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait(timeout=STOP_S)


@contextmanager
def running(name, args, folder):
    process = Process(name, args, folder)
    try:
        yield process
    finally:
        process.kill()


class Client:
    """A test node in its own rclpy context: image publishers and subscriptions whose
    messages are kept by stamp (ns) in ``received[topic]``."""

    def __init__(self, topics, namespace=''):
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('process_tester', namespace=namespace,
                                      context=self.context)
        self.received, self._lock = {topic: {} for topic in topics}, threading.Lock()
        self.subscriptions = [self.node.create_subscription(
            kind, topic, lambda m, t=topic: self._store(t, m), RELIABLE)
            for topic, kind in topics.items()]
        self.images = [self.node.create_publisher(Image, f'cam{c}/image_raw', RELIABLE)
                       for c in (0, 1)]
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def _store(self, topic, msg):
        with self._lock:
            self.received[topic][stamp_to_ns(msg.header.stamp)] = msg

    def messages(self, topic):
        with self._lock:
            return dict(self.received[topic])

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture
def client_of():
    made = []

    def make(topics, namespace=''):
        made.append(Client(topics, namespace))
        return made[-1]
    yield make
    for client in made:
        client.close()


def assert_clean_exit(process):
    code = process.interrupt()
    assert code == 0 and 'Traceback' not in process.stderr, (
        f'{process.name} exited {code} after SIGINT:\n{process.stderr}')


def round_trip(client, rig, params_file, stderr):
    """Once the node process is discovered: a rendered pair out, its disparity back,
    checked against the pipeline; returns the DisparityImage. ``stderr()``: the node's."""
    wait_until(lambda: all(p.get_subscription_count() > 0 for p in client.images)
               and client.subscriptions[0].get_publisher_count() > 0, START_S,
               f'discovery of the disparity_node process; its stderr:\n{stderr()}')
    image0, image1 = render(rig)
    stamp = client.node.get_clock().now().to_msg()
    for cam, image in enumerate((image0, image1)):
        msg = conversions.numpy_to_image(image, 'rgb8', frame_id=f'cam{cam}_optical')
        msg.header.stamp = stamp
        client.images[cam].publish(msg)
    key = stamp_to_ns(stamp)
    wait_until(lambda: key in client.messages('disparity'), START_S,
               f'/disparity stamped {key}; node stderr:\n{stderr()}')
    msg = client.messages('disparity')[key]
    result = pipeline_of(params_file)(image0, image1)
    np.testing.assert_array_equal(disparity_pixels(msg), expected_image(result))
    return msg


def test_disparity_node_process_gives_the_pipeline_output_and_exits_cleanly(tmp_path,
                                                                            client_of):
    rig = small_rig()
    params_file = write_small_params(tmp_path / 'params.yaml', rig)
    client = client_of({'disparity': DisparityImage})
    with running('disparity_node', ['--ros-args', '--params-file', str(params_file)],
                 tmp_path) as node:
        msg = round_trip(client, rig, params_file, lambda: node.stderr)
        assert msg.header.frame_id == 'cam0_optical_rect'
        assert_clean_exit(node)


def test_sigint_while_pairs_stream_in_and_frames_go_out_exits_cleanly(tmp_path, client_of):
    """Ctrl-C lands while callbacks take images and the worker publishes: rclpy shuts the
    context down under both, which must still end in exit code 0 without a traceback.

    Large (640 px) images keep the executor inside takes much of the time, where a
    KeyboardInterrupt used to surface as a RuntimeError traceback, and the worker's
    publish on the dead context was logged as a pipeline error. Where the signal lands
    is chance: this catches such a race in some runs, not in every one.
    """
    rig = make_rig(fisheye_size=640, erp_size=(96, 96))
    params_file = write_small_params(tmp_path / 'params.yaml', rig)
    client = client_of({'disparity': DisparityImage})
    messages = [conversions.numpy_to_image(image, 'rgb8', frame_id=f'cam{cam}_optical')
                for cam, image in enumerate(render(rig))]
    stop = threading.Event()

    def stream():
        while not stop.wait(0.002):
            stamp = client.node.get_clock().now().to_msg()
            for publisher, msg in zip(client.images, messages):
                msg.header.stamp = stamp
                publisher.publish(msg)
    for _ in range(2):
        with running('disparity_node', ['--ros-args', '--params-file', str(params_file)],
                     tmp_path) as node:
            wait_until(lambda: all(p.get_subscription_count() > 0 for p in client.images),
                       START_S, f'discovery; node stderr:\n{node.stderr}')
            stop.clear()
            sender = threading.Thread(target=stream, daemon=True)
            sender.start()
            try:
                before = len(client.messages('disparity'))
                wait_until(lambda: len(client.messages('disparity')) >= before + 5, START_S,
                           f'disparities while streaming; node stderr:\n{node.stderr}')
                time.sleep(0.3)  # the SIGINT lands at a random point of the stream
                assert_clean_exit(node)
                assert 'pipeline error' not in node.stderr, node.stderr
            finally:
                stop.set()
                sender.join(timeout=2.0)


@pytest.mark.parametrize('gap_s', [0.01, 0.3])
def test_a_second_sigint_during_shutdown_still_exits_cleanly(tmp_path, client_of, gap_s):
    """A double Ctrl-C (or a launcher forwarding the terminal's SIGINT as well): the
    second signal lands in the worker's stop (10 ms) or after it (0.3 s); either way
    exit code 0 and no traceback, as after one."""
    rig = small_rig()
    params_file = write_small_params(tmp_path / 'params.yaml', rig)
    client = client_of({'disparity': DisparityImage})
    with running('disparity_node', ['--ros-args', '--params-file', str(params_file)],
                 tmp_path) as node:
        round_trip(client, rig, params_file, lambda: node.stderr)
        node.popen.send_signal(signal.SIGINT)
        time.sleep(gap_s)
        if node.popen.poll() is None:
            node.popen.send_signal(signal.SIGINT)
        try:
            code = node.popen.wait(timeout=STOP_S)
        except subprocess.TimeoutExpired:
            raise AssertionError(f'still running {STOP_S} s after SIGINT') from None
        assert code == 0 and 'Traceback' not in node.stderr, (code, node.stderr)


def test_a_bad_params_file_stops_the_console_script_with_one_line(tmp_path):
    path = write_small_params(tmp_path / 'bad.yaml', small_rig())
    path.write_text(path.read_text().replace('orientation: left_right', 'orientation: diagonal'))
    assert 'diagonal' in path.read_text()
    done = subprocess.run([str(console_script('disparity_node')), '--ros-args',
                           '--params-file', str(path)], env=dds_env(), capture_output=True,
                          text=True, timeout=START_S, stdin=subprocess.DEVNULL)
    lines = [line for line in (done.stdout + done.stderr).splitlines() if line.strip()]
    assert done.returncode == 1 and len(lines) == 1, (done.returncode, lines)
    assert 'rig.orientation' in lines[0] and "'diagonal'" in lines[0]
    assert 'left_right | top_bottom' in lines[0] and 'Traceback' not in lines[0]


@pytest.mark.parametrize('override, expected', [
    ('topics.disparity:=""', "parameter topics.disparity: got '', expected a valid ROS topic"),
    ('topics.cam0_image:=bad//name', "topics.cam0_image: got 'bad//name', expected a valid ROS "
                                     "topic name (topic name must not contain repeated '/')"),
    ('qos_overrides./cam0/image_raw.subscription.reliability:=bogus',
     'parameter qos_overrides./cam0/image_raw.subscription.*: cannot create the subscription '
     'of /cam0/image_raw with these QoS overrides: Unexpected QoS override for policy '
     '`reliability`: `bogus`'),
    ('qos_overrides./disparity.publisher.history:=7',
     "qos_overrides./disparity.publisher.*: cannot create the publisher of /disparity with "
     "these QoS overrides: Trying to set parameter 'qos_overrides./disparity.publisher.history'"),
])
def test_a_bad_topic_name_or_qos_override_stops_start_up_with_one_line(tmp_path, override,
                                                                       expected):
    path = write_small_params(tmp_path / 'params.yaml', small_rig())
    done = subprocess.run([str(console_script('disparity_node')), '--ros-args',
                           '--params-file', str(path), '-p', override], env=dds_env(),
                          capture_output=True, text=True, timeout=START_S,
                          stdin=subprocess.DEVNULL)
    lines = [line for line in (done.stdout + done.stderr).splitlines() if line.strip()]
    assert done.returncode == 1 and len(lines) == 1, (done.returncode, lines)
    assert expected in lines[0] and 'Traceback' not in lines[0], lines[0]
    assert ', at /' not in lines[0]  # no C source locations


def test_sim_node_refuses_a_bad_qos_override_with_one_line(tmp_path):
    path = write_small_params(tmp_path / 'params.yaml', small_rig())
    done = subprocess.run([str(console_script('sim_node')), '--ros-args', '-p',
                           f'rig_params_file:={path}', '-p',
                           'qos_overrides./cam0/image_raw.publisher.reliability:=bogus'],
                          env=dds_env(), capture_output=True, text=True, timeout=START_S,
                          stdin=subprocess.DEVNULL)
    lines = [line for line in (done.stdout + done.stderr).splitlines() if line.strip()]
    assert done.returncode == 1 and len(lines) == 1, (done.returncode, lines)
    assert 'qos_overrides./cam0/image_raw.publisher.*' in lines[0], lines[0]


def test_sim_node_without_the_ament_index_says_what_to_set_in_one_line():
    env = {k: v for k, v in dds_env().items() if k != 'AMENT_PREFIX_PATH'}
    done = subprocess.run([str(console_script('sim_node'))], env=env, capture_output=True,
                          text=True, timeout=START_S, stdin=subprocess.DEVNULL)
    lines = [line for line in (done.stdout + done.stderr).splitlines() if line.strip()]
    assert done.returncode == 1 and len(lines) == 1, (done.returncode, lines)
    assert 'rig_params_file' in lines[0] and 'AMENT_PREFIX_PATH' in lines[0]


def test_sim_node_feeds_disparity_node_and_both_exit_cleanly(tmp_path, client_of):
    """sim_node -> disparity_node, both processes: the images are the rendered scene,
    /disparity is the pipeline's output for them and close to sim_node's ground truth."""
    rig = small_rig()
    params_file = write_small_params(tmp_path / 'params.yaml', rig)
    client = client_of({'disparity': DisparityImage, 'gt/disparity': Image,
                        'cam0/image_raw': Image})
    sim_args = ['--ros-args', '-p', f'rig_params_file:={params_file}', '-p', 'seed:=4',
                '-p', 'rate_hz:=5.0', '-p', 'publish_gt:=true']
    with running('disparity_node', ['--ros-args', '--params-file', str(params_file)],
                 tmp_path) as node, running('sim_node', sim_args, tmp_path) as sim:
        def both():
            truth, disparity = client.messages('gt/disparity'), client.messages('disparity')
            return sorted(set(truth) & set(disparity) & set(client.messages('cam0/image_raw')))
        wait_until(lambda: both(), START_S, 'a stamp on /disparity, gt/disparity and '
                   f'cam0/image_raw\nsim_node:\n{sim.stderr}\ndisparity_node:\n{node.stderr}')
        stamp = both()[0]
        image0, image1 = render(rig, seed=4)
        sent = client.messages('cam0/image_raw')[stamp]
        np.testing.assert_array_equal(conversions.image_to_numpy(sent), image0)
        disparity = disparity_pixels(client.messages('disparity')[stamp])
        np.testing.assert_array_equal(
            disparity, expected_image(pipeline_of(params_file)(image0, image1)))
        truth_msg = client.messages('gt/disparity')[stamp]
        assert (truth_msg.encoding, truth_msg.width, truth_msg.height) == ('32FC1', 96, 96)
        truth = conversions.image_to_numpy(truth_msg)
        assert set(np.unique(truth[truth < 0])) == {-1.0}
        valid = (truth >= 0) & (disparity >= 0)
        assert valid.mean() > 0.5
        assert np.abs(disparity[valid] - truth[valid]).mean() < 1.0
        assert_clean_exit(sim)
        assert_clean_exit(node)


def children_of(pid):
    """Process ids whose parent is ``pid`` (from /proc)."""
    found = []
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / 'stat').read_text().rsplit(')', 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def test_worker_process_node_exits_cleanly_on_ctrl_c_of_its_process_group(tmp_path,
                                                                          client_of):
    """A terminal's Ctrl-C reaches the node and its pipeline process at once: the child
    ignores it, the node stops it, both are gone with exit code 0 and no shared memory
    is left behind."""
    rig = small_rig('top_bottom')
    params_file = write_small_params(tmp_path / 'params.yaml', rig, worker_process=True)
    client = client_of({'disparity': DisparityImage})
    shm_before = set(os.listdir('/dev/shm'))
    err_path = tmp_path / 'node.stderr'
    with open(err_path, 'wb') as err:
        popen = subprocess.Popen([str(console_script('disparity_node')), '--ros-args',
                                  '--params-file', str(params_file)], env=dds_env(),
                                 stdin=subprocess.DEVNULL, stdout=err, stderr=err,
                                 start_new_session=True)
    try:
        stderr = lambda: err_path.read_text(errors='replace')
        round_trip(client, rig, params_file, stderr)
        children = children_of(popen.pid)
        assert children, 'no pipeline process'
        os.killpg(popen.pid, signal.SIGINT)
        code = popen.wait(timeout=STOP_S)
        assert code == 0 and 'Traceback' not in stderr(), stderr()
        wait_until(lambda: not any(Path(f'/proc/{c}').exists() for c in children), STOP_S,
                   'the pipeline process to end')
        assert not {n for n in set(os.listdir('/dev/shm')) - shm_before
                    if n.startswith('psm_')}
    finally:
        if popen.poll() is None:
            os.killpg(popen.pid, signal.SIGKILL)
            popen.wait(timeout=STOP_S)
