"""Synthetic spherical stereo: ray-traced fisheye pairs with exact ground truth.

A scene of analytic primitives (`primitives`, `scenes`) is traced (`tracer`)
through a rig's cameras (`render`) and on cam0's ERP grid (`groundtruth`);
`dataset` writes frames to a dataset folder that `reader` validates and reads;
`benchmark` keeps the standard benchmark folders in a cache.
"""
from .benchmark import BENCHMARKS, benchmark_dataset
from .dataset import generate_dataset, write_dataset
from .groundtruth import GroundTruth, compute_ground_truth
from .primitives import Box, Cylinder, Material, Plane, Sky, Sphere
from .reader import Dataset, DatasetError, Frame
from .render import Photometric, render_camera, render_pair
from .scenes import SCENE_KINDS, make_scene
from .tracer import Hit, Scene, trace

__all__ = ['BENCHMARKS', 'Box', 'Cylinder', 'Dataset', 'DatasetError', 'Frame', 'GroundTruth',
           'Hit', 'Material', 'Photometric', 'Plane', 'SCENE_KINDS', 'Scene', 'Sky', 'Sphere',
           'benchmark_dataset', 'compute_ground_truth', 'generate_dataset', 'make_scene',
           'render_camera', 'render_pair', 'trace', 'write_dataset']
