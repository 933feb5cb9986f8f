"""Packaging of sphstereo_ros as a ROS 2 ament_python package."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'sphstereo_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml') + glob('config/*.xml'))),
        ('share/' + PACKAGE + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    install_requires=['setuptools'],
    zip_safe=False,  # installed as plain files, where ament and `ros2 run` look
    maintainer='sphstereo_ros maintainers',
    maintainer_email='maintainers@sphstereo-ros.invalid',
    description='Omnidirectional (fisheye / 360) stereo disparity for ROS 2 via '
                'baseline-aligned equirectangular rectification and optical flow.',
    license='BSD-3-Clause',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'disparity_node = sphstereo_ros.ros.entry:disparity_node',
            'managed_disparity_node = sphstereo_ros.ros.entry:managed_disparity_node',
            'sim_node = sphstereo_ros.ros.entry:sim_node',
            'sphstereo = sphstereo_ros.cli:console_main',
        ],
    },
)
