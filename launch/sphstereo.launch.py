"""Start disparity_node with a shipped rig file (and, optionally, the depth views and a
synthetic camera): docs/node.md, "Launch".

    ros2 launch sphstereo_ros sphstereo.launch.py rig:=top_bottom views:=true sim:=true

Arguments:
    rig: left_right | top_bottom (a shipped rig file), or the path of your own.
    params_file: a further params file, read after the rig's (your tuning); empty: none.
    views: true adds config/views.yaml (three 90-degree pinhole depth views).
    sim: true also starts sim_node rendering the same rig (no cameras needed).
    managed: true starts managed_disparity_node, the lifecycle node, instead.
    namespace: the namespace of both nodes; node_name: the disparity node's name.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'sphstereo_ros'
ARGUMENTS = (
    ('rig', 'left_right', 'left_right, top_bottom, or the path of a rig params file'),
    ('params_file', '', 'a further params file, read after the rig file; empty: none'),
    ('views', 'false', 'true: add config/views.yaml (three pinhole depth views)'),
    ('sim', 'false', 'true: also start sim_node, rendering the same rig'),
    ('managed', 'false', 'true: start managed_disparity_node (lifecycle) instead'),
    ('namespace', '', 'namespace of the nodes'),
    ('node_name', 'disparity_node', 'name of the disparity node'),
)


def _true(text: str) -> bool:
    if text.lower() not in ('true', 'false'):
        raise ValueError(f'expected true or false, got {text!r}')
    return text.lower() == 'true'


def nodes(context):
    """The nodes of the resolved arguments (an OpaqueFunction's actions)."""
    value = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    share = FindPackageShare(PACKAGE).perform(context)
    rig = value['rig']
    rig_file = os.path.join(share, 'config', f'{rig}.yaml') \
        if rig in ('left_right', 'top_bottom') else rig
    if not os.path.isfile(rig_file):
        raise FileNotFoundError(f'rig: {rig_file} is not a file (left_right, top_bottom or '
                                'the path of a rig params file)')
    params = [rig_file]
    if _true(value['views']):
        params.append(os.path.join(share, 'config', 'views.yaml'))
    if value['params_file']:
        params.append(value['params_file'])
    arguments = [word for path in params for word in ('--params-file', path)]
    executable = 'managed_disparity_node' if _true(value['managed']) else 'disparity_node'
    actions = [Node(package=PACKAGE, executable=executable, name=value['node_name'],
                    namespace=value['namespace'], output='screen',
                    ros_arguments=arguments)]
    if _true(value['sim']):
        actions.append(Node(package=PACKAGE, executable='sim_node', name='sim_node',
                            namespace=value['namespace'], output='screen',
                            parameters=[{'rig_params_file': rig_file}]))
    return actions


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, default, text in ARGUMENTS] + [OpaqueFunction(function=nodes)])
