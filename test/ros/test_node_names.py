"""The names common setups use: the shipped files under any node name, start-up errors
with the node's real name, and `ros2 param dump` of a running node loading back."""
import subprocess
import threading

import rclpy
import yaml
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from sphstereo_ros.ros.disparity_node import DisparityNode
from sphstereo_ros.ros.spin import logger_name
from test_node_edges import _lines
from test_node_process import console_script, dds_env
from test_node_support import small_rig, write_small_params


def test_a_start_up_error_carries_the_remapped_name(repo_root, tmp_path):
    done = subprocess.run(
        [str(console_script('disparity_node')), '--ros-args', '--params-file',
         str(repo_root / 'config' / 'left_right.yaml'), '-p', 'rig.orientation:=diagonal',
         '-r', '__node:=stereo_front', '-r', '__ns:=/robot'],
        env=dds_env(), text=True, capture_output=True, timeout=60, stdin=subprocess.DEVNULL)
    lines = _lines(done.stdout + done.stderr)
    assert done.returncode == 1 and len(lines) == 1, (done.returncode, lines)
    assert '[robot.stereo_front]: parameter rig.orientation: got ' in lines[0], lines
    path = tmp_path / 'missing.yaml'
    done = subprocess.run([str(console_script('disparity_node')), '--ros-args', '--params-file',
                           str(path), '-r', '__node:=stereo_back'], env=dds_env(), text=True,
                          capture_output=True, timeout=60, stdin=subprocess.DEVNULL)
    assert done.returncode == 2 and '[stereo_back]: cannot start: params file' in done.stderr
    assert logger_name(['--ros-args', '-r', 'other:__node:=x'], 'disparity_node') == \
        'disparity_node'


def dump(node_name: str) -> dict:
    """What ``ros2 param dump`` writes for ``node_name``: every parameter through the
    node's real ListParameters and GetParameters services (from a process-like context of
    its own, without the node's remaps), nested at the dots, an unset one as null."""
    context = Context()
    rclpy.init(context=context, args=[])
    client_node = Node('param_dumper', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client_node)
    try:
        client = AsyncParameterClient(client_node, node_name)
        assert client.wait_for_services(timeout_sec=10.0)
        future = client.list_parameters()
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        names = sorted(future.result().result.names)
        future = client.get_parameters(names)
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        values = future.result().values
    finally:
        executor.shutdown()
        client_node.destroy_node()
        rclpy.shutdown(context=context)
    tree = {}
    for name, value in zip(names, values):
        *sections, key = name.split('.')
        place = tree
        for section in sections:
            place = place.setdefault(section, {})
        place[key] = parameter_value_to_python(value)
    return {node_name: {'ros__parameters': tree}}


class Running:
    """A DisparityNode of ``args`` spun by an executor thread (its services answer)."""

    def __init__(self, args):
        self.context = Context()
        rclpy.init(context=self.context, args=['--ros-args', *args])
        self.node = DisparityNode(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def values(self) -> dict:
        return {name: p.value for name, p in self.node._parameters.items()}

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def test_a_param_dump_of_a_running_node_loads_back(tmp_path):
    rig = small_rig()
    path = write_small_params(tmp_path / 'p.yaml', rig, '/**', views={
        'names': ['front'], 'front': {'yaw_deg': 10.0, 'width': 32, 'height': 24}},
        flow={'backend': 'dis', 'dis': {'finest_scale': 1}})
    running = Running(['--params-file', str(path), '-r', '__node:=stereo_front'])
    try:
        assert running.node.get_fully_qualified_name() == '/stereo_front'
        dumped = dump('/stereo_front')
        before = running.values()
    finally:
        running.close()
    text = yaml.dump(dumped, default_flow_style=False)
    assert 'patch_size: null' in text  # an unset parameter is there, as null
    dump_file = tmp_path / 'dump.yaml'
    dump_file.write_text(text)
    running = Running(['--params-file', str(dump_file), '-r', '__node:=stereo_front'])
    try:
        after = running.values()
    finally:
        running.close()
    assert after == before
    assert after['flow.dis.patch_size'] is None and after['views.front.yaw_deg'] == 10.0
    assert after['flow.dis.finest_scale'] == 1
