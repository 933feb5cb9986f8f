"""Virtual pinhole views and a horizontal scan, cut out of the range on the ERP grid.

Consumers that know only a pinhole camera (nvblox, depth_image_proc, RTAB-Map,
depthimage_to_laserscan) take a depth image with its K; 2-D costmaps and slam_toolbox
take a ``LaserScan``. Both are resampled here from the range along each ERP ray, with
exact geometry and no mixing of foreground and background across an edge:

- **View**: a pixel's ray is that of a pinhole camera (zero distortion, square pixels,
  principal point at the image centre, ``cx = (width - 1) / 2``) whose axes are its
  parent frame's (cam0's or the rect frame's) turned by a yaw and a pitch. Its depth is
  the ray's Z in the view frame, from the range of the **nearest** ERP pixel (no
  interpolation between neighbours: a depth is always one the ERP grid measured). A
  pixel whose nearest ERP pixel is invalid, or lies outside the grid, is invalid.
- **Scan**: the frame's horizontal plane (the optical frame's x-z plane, y down) is cut
  into angle bins; each reading is the smallest horizontal distance of the valid points
  whose height lies in a band, as pointcloud_to_laserscan does.

Frames: an optical frame (x right, y down, z forward). Yaw turns a view to the left
(about -y, counter-clockwise seen from above, as REP-103's yaw), pitch turns it up. The
scan's frame is its parent turned to x forward, y left, z up (REP-103), angles counter-
clockwise from x.

This module imports no ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

#: Depth encodings of a view: metres (NaN invalid) or millimetres (0 invalid, REP-118).
ENCODINGS = ('32FC1', '16UC1')
#: The parent frames of a view or the scan: cam0's optical frame, or the rect frame.
AXES = ('cam0', 'rect')


@dataclass(frozen=True)
class ViewSpec:
    """One virtual pinhole view (the ``views.<name>.*`` parameters)."""

    name: str
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    fov_deg: float = 90.0      # horizontal
    width: int = 320
    height: int = 320
    axes: str = 'cam0'
    encoding: str = '32FC1'
    image: bool = False

    @property
    def focal_px(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.fov_deg) / 2.0)

    @property
    def K(self) -> np.ndarray:
        """``(3, 3)`` intrinsics: square pixels, the principal point at the centre."""
        f = self.focal_px
        return np.array([[f, 0.0, (self.width - 1) / 2.0], [0.0, f, (self.height - 1) / 2.0],
                         [0.0, 0.0, 1.0]])


def turned_axes(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """``(3, 3)`` rotation whose columns are the turned frame's x, y, z axes in the
    parent optical frame: yaw to the left, then pitch up (x stays horizontal)."""
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    z = np.array([-math.sin(yaw) * math.cos(pitch), -math.sin(pitch),
                  math.cos(yaw) * math.cos(pitch)])
    x = np.array([math.cos(yaw), 0.0, math.sin(yaw)])
    return np.stack([x, np.cross(z, x), z], axis=1)


#: The scan frame's axes (x forward, y left, z up) in its parent optical frame.
SCAN_AXES = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def parent_rotation(axes: str, r_rect0: np.ndarray) -> np.ndarray:
    """Rotation from ``axes`` (``cam0`` or ``rect``) to cam0's frame: ``X_cam0 = R X``."""
    if axes not in AXES:
        raise ValueError(f'axes: expected one of {AXES}, got {axes!r}')
    return np.eye(3) if axes == 'cam0' else np.asarray(r_rect0, float).T


@dataclass(frozen=True)
class ViewMaps:
    """What one view needs per frame, built once per rig (:func:`view_maps`)."""

    spec: ViewSpec
    rotation: np.ndarray    # (3, 3): the view's axes in cam0's frame (X_cam0 = R X_view)
    index: np.ndarray       # (h, w) int64 flat index of the nearest ERP pixel, -1 outside
    nearest: np.ndarray     # (h, w, 2) int16 (x, y) of that pixel, -1 outside (cv2.remap)
    z_per_m: np.ndarray     # (h, w) float32: the view ray's Z per metre of range
    map_x: np.ndarray       # (h, w) float32 continuous ERP coordinates (for the image)
    map_y: np.ndarray
    seen: float             # share of the view's pixels inside both cameras' views

    @property
    def K(self) -> np.ndarray:
        return self.spec.K


def view_maps(spec: ViewSpec, grid, r_rect0: np.ndarray, valid: np.ndarray) -> ViewMaps:
    """The :class:`ViewMaps` of ``spec`` on the ERP ``grid`` of a rig with ``R_rect0``;
    ``valid``: the ERP pixels inside both cameras' fields of view (``ErpMaps.valid``)."""
    rotation = parent_rotation(spec.axes, r_rect0) @ turned_axes(spec.yaw_deg, spec.pitch_deg)
    u, v = np.meshgrid(np.arange(spec.width, dtype=np.float64),
                       np.arange(spec.height, dtype=np.float64))
    K = spec.K
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)],
                    axis=-1)
    norm = np.linalg.norm(rays, axis=-1)
    rect = (rays / norm[..., None]) @ (np.asarray(r_rect0, float) @ rotation).T
    pixels = grid.pixels_of_angles(*grid.angles_of_rays(rect))
    x, y = np.rint(pixels[..., 0]), np.rint(pixels[..., 1])
    inside = (x >= 0) & (x < grid.width) & (y >= 0) & (y < grid.height)
    index = np.where(inside, y * grid.width + x, -1).astype(np.int64)
    seen = np.zeros(index.shape, bool)
    seen[inside] = np.asarray(valid).ravel()[index[inside]]
    nearest = np.stack([np.where(inside, x, -1), np.where(inside, y, -1)], axis=-1)
    return ViewMaps(spec=spec, rotation=rotation, index=index,
                    nearest=nearest.astype(np.int16),
                    z_per_m=(1.0 / norm).astype(np.float32),
                    map_x=pixels[..., 0].astype(np.float32),
                    map_y=pixels[..., 1].astype(np.float32), seen=float(seen.mean()))


def view_depth(range_m: np.ndarray, maps: ViewMaps) -> np.ndarray:
    """``(h, w)`` float32 depth in metres (Z in the view frame), NaN invalid: the range of
    the nearest ERP pixel (an integer map: OpenCV's remap copies that pixel, NaN outside
    the grid) times the ray's Z per metre."""
    picked = cv2.remap(np.asarray(range_m, np.float32), maps.nearest, None, cv2.INTER_NEAREST,
                       borderMode=cv2.BORDER_CONSTANT, borderValue=float('nan'))
    return cv2.multiply(picked, maps.z_per_m)


def depth_millimetres(depth_m: np.ndarray) -> np.ndarray:
    """uint16 millimetres of a depth in metres, 0 where invalid or beyond 65.535 m."""
    with np.errstate(invalid='ignore'):
        mm = np.rint(np.nan_to_num(depth_m, nan=0.0) * 1000.0)
        mm[(mm < 0) | (mm > 65535)] = 0
    return mm.astype(np.uint16)


def view_image(erp_image: np.ndarray, maps: ViewMaps) -> np.ndarray:
    """The cam0 ERP image resampled to the view (bilinear; black outside the grid)."""
    return cv2.remap(erp_image, maps.map_x, maps.map_y, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)


# -- the scan ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class ScanSpec:
    """The horizontal scan (the ``scan.*`` parameters); angles in degrees, counter-
    clockwise from the frame's forward axis, heights in metres above its centre."""

    axes: str = 'cam0'
    angle_min_deg: float = -90.0
    angle_max_deg: float = 90.0
    angle_increment_deg: float = 0.5
    min_height_m: float = -0.1
    max_height_m: float = 0.1

    @property
    def count(self) -> int:
        return int(math.floor((self.angle_max_deg - self.angle_min_deg)
                              / self.angle_increment_deg + 1e-9)) + 1


@dataclass(frozen=True)
class ScanMaps:
    """What the scan needs per frame, built once per rig (:func:`scan_maps`)."""

    spec: ScanSpec
    rotation: np.ndarray    # (3, 3): the scan frame's axes in cam0's frame
    order: np.ndarray       # ERP flat indices of the pixels in some bin, sorted by bin
    starts: np.ndarray      # the first position in ``order`` of each non-empty bin
    bins: np.ndarray        # the bin of each of ``starts``
    up: np.ndarray          # (len(order),) float32 height per metre of range
    across: np.ndarray      # (len(order),) float32 horizontal distance per metre


def scan_maps(spec: ScanSpec, grid, r_rect0: np.ndarray, range_min: float = 0.0) -> ScanMaps:
    """The :class:`ScanMaps` of ``spec`` on ``grid``; with ``range_min`` > 0 only the
    pixels whose ray can meet the height band at that range or farther are read (a ray
    steeper than ``max_height_m / range_min`` reaches the band only nearer: a third of a
    640 x 640 grid is read for a 0.1 m band at 0.25 m)."""
    if not spec.angle_min_deg < spec.angle_max_deg:
        raise ValueError(f'scan.angle_min_deg {spec.angle_min_deg:g} must be below '
                         f'scan.angle_max_deg {spec.angle_max_deg:g}')
    if not spec.min_height_m < spec.max_height_m:
        raise ValueError(f'scan.min_height_m {spec.min_height_m:g} must be below '
                         f'scan.max_height_m {spec.max_height_m:g}')
    rotation = parent_rotation(spec.axes, r_rect0) @ SCAN_AXES
    # rect rays -> cam0 (R_rect0.T) -> scan frame (rotation.T), as row vectors
    rays = grid.rays_in_rect() @ (np.asarray(r_rect0, float) @ rotation)
    x, y, z = rays[..., 0].ravel(), rays[..., 1].ravel(), rays[..., 2].ravel()
    angle = np.degrees(np.arctan2(y, x))
    step = spec.angle_increment_deg
    bin_of = np.floor((angle - spec.angle_min_deg) / step + 0.5).astype(np.int64)
    inside = (bin_of >= 0) & (bin_of < spec.count)
    if range_min > 0:  # height = r * up within the band for some r >= range_min
        inside &= (z >= spec.min_height_m / range_min) & (z <= spec.max_height_m / range_min)
    pixels = np.flatnonzero(inside)
    order = pixels[np.argsort(bin_of[pixels], kind='stable')]
    sorted_bins = bin_of[order]
    starts = np.flatnonzero(np.r_[True, sorted_bins[1:] != sorted_bins[:-1]]) \
        if order.size else np.zeros(0, np.int64)
    return ScanMaps(spec=spec, rotation=rotation, order=order, starts=starts,
                    bins=sorted_bins[starts] if order.size else np.zeros(0, np.int64),
                    up=z[order].astype(np.float32),
                    across=np.hypot(x, y)[order].astype(np.float32))


def scan_ranges(range_m: np.ndarray, maps: ScanMaps, range_min: float,
                range_max: float) -> np.ndarray:
    """``(count,)`` float32 readings (REP-117): the smallest horizontal distance of the
    valid points in the height band per bin; ``-inf`` below ``range_min``, ``+inf``
    beyond ``range_max``, NaN where the bin has no valid point in the band."""
    spec = maps.spec
    ranges = np.full(spec.count, np.nan, np.float32)
    if not maps.order.size:
        return ranges
    r = np.take(np.asarray(range_m, np.float32).ravel(), maps.order)
    height = r * maps.up
    with np.errstate(invalid='ignore'):
        inband = (height >= spec.min_height_m) & (height <= spec.max_height_m)
    distance = np.where(inband, r * maps.across, np.float32(np.inf))  # NaN range: not inband
    nearest = np.minimum.reduceat(distance, maps.starts)
    found = np.isfinite(nearest)
    readings = nearest[found]
    readings = np.where(readings < range_min, -np.inf,
                        np.where(readings > range_max, np.inf, readings))
    ranges[maps.bins[found]] = readings
    return ranges
