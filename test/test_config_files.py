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


@pytest.mark.parametrize('rig_file', ['left_right.yaml', 'top_bottom.yaml'])
def test_the_views_file_adds_three_views_that_the_grid_fills(repo_root, rig_file):
    """config/views.yaml beside a shipped rig file, as two --params-file: three 90-degree
    views that each lie wholly inside the ERP grid and see the cameras' common field."""
    from sphstereo_ros.config import node_config, pipeline_config
    from sphstereo_ros.ros import node_params, outputs
    from sphstereo_ros.pipelines import make_pipeline
    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file',
                                      str(repo_root / 'config' / rig_file), '--params-file',
                                      str(repo_root / 'config' / 'views.yaml')])
    try:
        node = Node('stereo_front', context=context)
        try:
            node_params.check_given(node)
            values = node_params.declare(node, node_params.specs_for(
                node_params.overrides(node)))
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    settings = node_config(values)
    assert [(v.name, v.yaw_deg, v.fov_deg, v.width) for v in settings.view_list] == [
        ('left', 45.0, 90.0, 320), ('front', 0.0, 90.0, 320), ('right', -45.0, 90.0, 320)]
    pipeline = make_pipeline(pipeline_config(node_params.pipeline_params(values)),
                             **outputs.pipeline_needs(settings))
    prepared = outputs.prepare(pipeline, settings)
    for view in settings.view_list:
        maps = prepared[f'views/{view.name}/depth']
        assert (maps.index >= 0).all() and maps.seen > 0.99, view.name
