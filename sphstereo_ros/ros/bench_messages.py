"""The ROS message steps that ``sphstereo bench`` times around the pipeline: a bgr8
``sensor_msgs/Image`` pair to RGB numpy arrays, and the disparity to a
``stereo_msgs/DisparityImage``, as disparity_node converts them."""
from __future__ import annotations

import math

import cv2
from std_msgs.msg import Header

from ..benchmarking.timing import Messages
from ..geometry.erp import build_maps
from . import conversions

WHAT = 'bgr8 sensor_msgs/Image pair -> RGB numpy; disparity -> stereo_msgs/DisparityImage'


def messages() -> Messages:
    """Image encode and decode (no disparity builder yet: it needs the rig)."""
    def encode(rgb):
        return conversions.numpy_to_image(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), 'bgr8',
                                          header=Header(frame_id='cam0'))

    return Messages(encode=encode, decode=lambda msg: conversions.image_to_numpy(msg, want='rgb'),
                    disparity=None)


def with_disparity(messages: Messages, rig) -> Messages:
    """``messages`` with the DisparityImage builder of ``rig`` (valid window computed once)."""
    window = conversions.roi_from_mask(build_maps(rig).valid)
    header = Header(frame_id='cam0')
    maximum = math.asin(0.5) * rig.erp.f_alpha  # the node's bound without a minimum range

    def disparity(d):
        return conversions.disparity_to_message(
            d, header=header, f=rig.erp.f_alpha, t=rig.baseline, min_disparity=0.0,
            max_disparity=maximum, delta_d=0.0625, valid_window=window)

    return Messages(encode=messages.encode, decode=messages.decode, disparity=disparity)
