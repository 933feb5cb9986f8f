"""The shipped parameter files, read by rcl itself (as ``--params-file`` does)."""
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node

from sphstereo_ros.params import load_params_file


@pytest.mark.parametrize('name', ['left_right.yaml', 'top_bottom.yaml'])
@pytest.mark.parametrize('namespace', ['/', '/rig', '/robot/front'])
def test_the_config_files_reach_the_node_in_any_namespace(repo_root, name, namespace):
    path = repo_root / 'config' / name
    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(path)])
    try:
        node = Node('disparity_node', namespace=namespace, context=context,
                    automatically_declare_parameters_from_overrides=True)
        try:
            got = {p.name: p.value for p in node._parameters.values()}
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    expected = load_params_file(path)
    assert got['rig.orientation'] == name.split('.')[0]
    assert {k: got.get(k) for k in expected} == {
        k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in expected.items()}


def test_a_node_without_a_params_file_says_to_give_one():
    from sphstereo_ros.geometry.rig import ConfigError
    from sphstereo_ros.ros.disparity_node import DisparityNode
    context = Context()
    rclpy.init(context=context, args=[])
    try:
        with pytest.raises(ConfigError, match=r'^rig.orientation: missing \(required parameter\):'
                                              r' .*--params-file config/left_right.yaml'):
            DisparityNode(context=context)
    finally:
        rclpy.shutdown(context=context)
