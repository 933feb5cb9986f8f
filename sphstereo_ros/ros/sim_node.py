"""sim_node: a synthetic fisheye stereo rig that publishes a rendered scene.

The rig comes from the same parameter file as disparity_node's (``rig_params_file``,
read with :func:`sphstereo_ros.params.load_params_file`, so its ``disparity_node:``
or ``/**:`` section). At start-up the scene is ray-traced once through both cameras
(and, with ``publish_gt``, its exact disparity on the rig's ERP grid); the messages
are built once. A timer then stamps and publishes them at ``rate_hz``: per tick only
the header stamps change, so publishing costs no per-pixel Python and little GIL time.

Topics (relative names, so namespaces and remapping work): ``cam0/image_raw`` and
``cam1/image_raw`` (sensor_msgs/Image, one stamp per pair); with ``publish_camera_info``
(default) ``cam0/camera_info`` and ``cam1/camera_info`` (sensor_msgs/CameraInfo of the
rig's intrinsics, same stamp, as a camera driver publishes them; only for the models a
CameraInfo can describe: ``equidistant``, ``plumb_bob``, ``rational_polynomial``); with ``publish_gt``, ``gt/disparity``
(sensor_msgs/Image 32FC1 on the ERP grid, same stamp; -1.0 where the ground truth is not
valid, as in DisparityImage). With ``image_transport: compressed`` the images go out on
``camN/image_raw/compressed`` instead (sensor_msgs/CompressedImage, JPEG or PNG, as
image_transport's ``compressed`` plugin names and formats them). Parameters:
:data:`SPECS`, docs/node.md.
"""
from __future__ import annotations

import functools
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Header

from ..config import rig_from_params
from ..params import ConfigError, load_params_file
from ..schema import FIXED, RECT_SUFFIX, Spec
from ..synthetic.groundtruth import compute_ground_truth
from ..synthetic.render import render_pair
from ..synthetic.scenes import SCENE_KINDS, make_scene
from . import conversions, node_params
from .disparity_node import image_qos
from .spin import spin_node

SIM_NODE_NAME = 'sim_node'
PACKAGE = 'sphstereo_ros'
DEFAULT_RIG = 'left_right.yaml'
ENCODINGS = ('rgb8', 'bgr8', 'mono8')
#: The value of invalid ground-truth pixels (docs/conventions.md: -1.0, below min_disparity 0).
GT_INVALID = -1.0
#: sim_node's own parameters (it is the synthetic camera, not part of the pipeline): all
#: read at start-up.
_s = functools.partial(Spec, change=FIXED)

SPECS = [
    _s('rig_params_file', 'str', '', "parameter YAML of the rig (disparity_node's schema, "
       'its disparity_node or /** section); empty: the installed config/left_right.yaml'),
    _s('scene', 'str', 'room', 'synthetic scene preset', choices=SCENE_KINDS),
    _s('seed', 'int', 0, 'seed of the scene (same seed, same scene)', low=0),
    _s('supersampling', 'int', 1, 'rays per pixel side when rendering (start-up cost grows '
       'with its square)', low=1, high=8),
    _s('rate_hz', 'float', 10.0, 'pairs published per second', low=0.0, low_open=True,
       high=1000.0),
    _s('encoding', 'str', 'rgb8', 'encoding of the published images', choices=ENCODINGS),
    _s('image_transport', 'str', 'raw', 'raw (sensor_msgs/Image on camN/image_raw) or '
       'compressed (sensor_msgs/CompressedImage on camN/image_raw/compressed)',
       choices=('raw', 'compressed')),
    _s('compressed_format', 'str', 'jpeg', 'codec of the compressed images',
       choices=tuple(conversions.CODECS)),
    _s('jpeg_quality', 'int', 95, 'JPEG quality of the compressed images', low=1, high=100),
    _s('image_reliability', 'str', 'reliable', 'reliability of the image publishers '
       '(reliable also serves best-effort subscribers)', choices=('best_effort', 'reliable')),
    _s('publish_camera_info', 'bool', True, 'also publish camN/camera_info with the '
       "rig's intrinsics (equidistant, plumb_bob and rational_polynomial cameras; others "
       'are skipped with a warning)'),
    _s('publish_gt', 'bool', False, 'also publish the ground-truth disparity on gt/disparity '
       '(32FC1, ERP pixels, -1 invalid)'),
    _s('cam0_frame_id', 'str', 'cam0_optical_frame', 'frame_id of cam0 images; the ground '
       "truth, on the ERP grid, carries the rect frame's: this + '" + RECT_SUFFIX + "'"),
    _s('cam1_frame_id', 'str', 'cam1_optical_frame', 'frame_id of cam1 images'),
    _s('hardware_id', 'str', 'synthetic_rig', 'hardware_id of its diagnostics (pairs '
       'published, on /diagnostics at 1 Hz)'),
]


@dataclass(frozen=True)
class Rendered:
    """Start-up output: uint8 (H, W, 3) RGB images and float32 (H, W) ground truth."""

    image0: np.ndarray
    image1: np.ndarray
    gt_disparity: np.ndarray | None


def default_rig_file() -> Path:
    """config/left_right.yaml of the installed package.

    Raises:
        ConfigError: the package is not in the ament index (AMENT_PREFIX_PATH).
    """
    try:
        share = Path(get_package_share_directory(PACKAGE))
    except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH not set at all
        raise ConfigError('parameter rig_params_file: empty and sphstereo_ros is not in the '
                          'ament index (set AMENT_PREFIX_PATH to the prefix it is installed '
                          'in, e.g. the virtual environment); or give a file: '
                          '-p rig_params_file:=config/left_right.yaml') from None
    return share / 'config' / DEFAULT_RIG


def load_rig(path: str):
    """The rig of a parameter file; errors name ``rig_params_file`` and the key."""
    path = path or str(default_rig_file())
    try:
        return rig_from_params(load_params_file(path))
    except ConfigError as exc:
        raise ConfigError(f'parameter rig_params_file ({path}): {exc}') from None


def gt_image(truth) -> np.ndarray:
    """(H, W) float32 ground-truth disparity, pixels; GT_INVALID where ``truth.valid`` is False
    (outside a field of view, occluded in cam1, or sky)."""
    return np.where(truth.valid, truth.disparity, GT_INVALID).astype(np.float32)


def render(rig, *, scene: str, seed: int, supersampling: int, with_gt: bool) -> Rendered:
    """Ray-trace ``scene`` (a preset of SCENE_KINDS, ``seed``) through ``rig``."""
    world = make_scene(scene, seed, camera_centres=np.stack([np.zeros(3), rig.cam1_centre]))
    image0, image1 = render_pair(world, rig, supersampling=supersampling)
    truth = gt_image(compute_ground_truth(world, rig)) if with_gt else None
    return Rendered(image0=image0, image1=image1, gt_disparity=truth)


def encode(image_rgb: np.ndarray, encoding: str) -> np.ndarray:
    """uint8 (H, W, 3) RGB in the layout of ``encoding`` (rgb8, bgr8 or mono8)."""
    if encoding == 'mono8':
        return cv2.cvtColor(image_rgb, cv2.COLOR_RGB2GRAY)
    return cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR) if encoding == 'bgr8' else image_rgb


class SimNode(node_params.StartupQosErrors, Node):
    """Publishes a rendered pair (and ground truth) at ``rate_hz``; kwargs go to ``Node``.

    Raises:
        ConfigError: a parameter value that is not allowed (the node is destroyed).
    """

    def __init__(self, **kwargs):
        super().__init__(SIM_NODE_NAME, **kwargs)
        try:
            self._configure()
        except BaseException:
            super().destroy_node()
            raise

    def _configure(self) -> None:
        values = node_params.declare(self, SPECS)
        rig = load_rig(values['rig_params_file'])
        self.rendered = render(rig, scene=values['scene'], seed=values['seed'],
                               supersampling=values['supersampling'],
                               with_gt=values['publish_gt'])
        encoding = values['encoding']
        compressed = values['image_transport'] == 'compressed'
        images = (self.rendered.image0, self.rendered.image1)
        if compressed:
            codec = values['compressed_format']
            self._prebuilt = [conversions.numpy_to_compressed(
                cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if encoding == 'mono8' else image,
                codec, quality=values['jpeg_quality'],
                header=Header(frame_id=values[f'cam{cam}_frame_id']))
                for cam, image in enumerate(images)]
        else:
            self._prebuilt = [conversions.numpy_to_image(
                encode(image, encoding), encoding, frame_id=values[f'cam{cam}_frame_id'])
                for cam, image in enumerate(images)]
        qos, overrides = image_qos(values['image_reliability']), QoSOverridingOptions
        kind, suffix = (CompressedImage, '/compressed') if compressed else (Image, '')
        self._outputs = [self.create_publisher(
            kind, f'cam{cam}/image_raw{suffix}', qos,
            qos_overriding_options=overrides.with_default_policies()) for cam in (0, 1)]
        if values['publish_camera_info']:
            self._add_camera_info(rig, values, qos)
        if values['publish_gt']:
            self._prebuilt.append(conversions.numpy_to_image(
                self.rendered.gt_disparity, '32FC1',
                frame_id=values['cam0_frame_id'] + RECT_SUFFIX))  # the ERP grid's frame
            self._outputs.append(self.create_publisher(
                Image, 'gt/disparity', qos,
                qos_overriding_options=overrides.with_default_policies()))
        self.create_timer(1.0 / values['rate_hz'], self._tick)
        self.published, self._hardware_id = 0, values['hardware_id']
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f"{values['scene']} scene (seed {values['seed']}), {rig.cam0.width} x "
            f"{rig.cam0.height} {encoding}"
            f"{' as ' + values['compressed_format'] if compressed else ''} at "
            f"{values['rate_hz']:g} Hz"
            f"{', ground truth on gt/disparity' if values['publish_gt'] else ''}")

    def _add_camera_info(self, rig, values, qos) -> None:
        for cam, camera in enumerate((rig.cam0, rig.cam1)):
            try:
                info = conversions.camera_to_info(camera, frame_id=values[f'cam{cam}_frame_id'])
            except ValueError as exc:
                self.get_logger().warning(f'cam{cam}/camera_info not published: {exc}')
                continue
            self._prebuilt.append(info)
            self._outputs.append(self.create_publisher(
                CameraInfo, f'cam{cam}/camera_info', qos,
                qos_overriding_options=QoSOverridingOptions.with_default_policies()))

    def _tick(self) -> None:
        stamp = self.get_clock().now().to_msg()
        # Counted first: a Ctrl-C landing between the publishes and the count would leave
        # a pair out of it, and a subscriber would seem to get more than was sent.
        self.published += 1
        for publisher, message in zip(self._outputs, self._prebuilt):
            message.header.stamp = stamp
            publisher.publish(message)

    def destroy_node(self) -> None:
        """Destroy the node; the count of pairs published goes to stderr (after a SIGINT
        /rosout is gone), as the last word of a run."""
        print(f'[sim_node] published {self.published} pairs', file=sys.stderr, flush=True)
        super().destroy_node()

    def _publish_diagnostics(self) -> None:
        """'sim_node: images' with the pairs published so far, to set against what a
        subscriber received (disparity_node's 'Received camN')."""
        now = self.get_clock().now().to_msg()
        status = DiagnosticStatus(
            name=f'{self.get_name()}: images', hardware_id=self._hardware_id,
            level=DiagnosticStatus.OK, message='Publishing',
            values=[KeyValue(key='Pairs published', value=str(self.published))])
        self._diagnostics.publish(DiagnosticArray(header=Header(stamp=now), status=[status]))


def main(args=None) -> int:
    """Console script: publish until Ctrl-C or ROS shutdown.

    Returns 0 after a clean shutdown, 1 for a parameter that is not allowed, 2 when
    ROS itself cannot start; no traceback.
    """
    return spin_node(SimNode, SIM_NODE_NAME, args)
