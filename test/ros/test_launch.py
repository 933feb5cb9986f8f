"""The shipped launch file, run by the real launch service: it starts disparity_node with
a rig file and the views file, and sim_node rendering the same rig, and their outputs
arrive. ``launch`` and ``launch_ros`` come with a ROS install (they are not wheels on
PyPI): where they cannot be imported, the test is skipped and says so."""
import signal
import subprocess
import sys
import time

import pytest
from sensor_msgs.msg import CameraInfo, Image
from stereo_msgs.msg import DisparityImage

from test_node_process import client_of, dds_env  # noqa: F401 (a fixture)
from test_node_support import wait_until

launch = pytest.importorskip(
    'launch', reason='launch is not installed (a ROS install brings it; not a wheel)')
launch_ros = pytest.importorskip(
    'launch_ros', reason='launch_ros is not importable (a ROS install brings it with '
                         'composition_interfaces; not wheels)')

NAMESPACE = '/launched'


#: What ``ros2 launch FILE name:=value ...`` does: the launch service in the main thread of
#: its own process (it must be the main thread: it handles SIGINT).
LAUNCHER = """
import sys
from launch import LaunchService
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
service = LaunchService(argv=[])
service.include_launch_description(IncludeLaunchDescription(
    PythonLaunchDescriptionSource(sys.argv[1]),
    launch_arguments=[tuple(a.split(':=', 1)) for a in sys.argv[2:]]))
sys.exit(service.run())
"""


def test_the_launch_file_starts_the_node_with_views_and_the_simulator(repo_root, client_of,
                                                                     tmp_path):
    client = client_of({'disparity': DisparityImage, 'views/front/depth': Image,
                        'views/front/camera_info': CameraInfo}, namespace=NAMESPACE)
    log = (tmp_path / 'launch.log').open('w')
    process = subprocess.Popen(
        [sys.executable, '-c', LAUNCHER, str(repo_root / 'launch' / 'sphstereo.launch.py'),
         'rig:=top_bottom', 'views:=true', 'sim:=true', f'namespace:={NAMESPACE}'],
        env=dds_env(), stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        wait_until(lambda: all(client.messages(t) for t in client.received)
                   or process.poll() is not None, 180,
                   "the launched nodes' disparity and front view")
        assert process.poll() is None, (tmp_path / 'launch.log').read_text()
        depth = next(iter(client.messages('views/front/depth').values()))
        assert (depth.width, depth.height, depth.encoding) == (320, 320, '32FC1')
        disparity = next(iter(client.messages('disparity').values()))
        assert (disparity.image.width, disparity.image.height) == (640, 640)
    finally:
        process.send_signal(signal.SIGINT)
        code = process.wait(timeout=60)
        log.close()
    text = (tmp_path / 'launch.log').read_text()
    assert code == 0 and 'Traceback' not in text, text


def test_a_wrong_rig_argument_names_it(repo_root):
    from launch import LaunchContext
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    source = PythonLaunchDescriptionSource(str(repo_root / 'launch' / 'sphstereo.launch.py'))
    context = LaunchContext()
    description = source.get_launch_description(context)
    context.launch_configurations.update({'rig': 'diagonal'})
    for entity in description.entities:
        if isinstance(entity, launch.actions.DeclareLaunchArgument):
            entity.visit(context)
    function = [e for e in description.entities
                if isinstance(e, launch.actions.OpaqueFunction)][0]
    start_s = time.monotonic()
    with pytest.raises(FileNotFoundError, match=r'rig: diagonal is not a file'):
        function.execute(context)
    assert time.monotonic() - start_s < 5
