"""The flow backend interface: registry, option checks and input validation at the door."""
import re

import numpy as np
import pytest

from sphstereo_ros import schema

from sphstereo_ros.disparity.flow.base import (FlowBackend, available_backends, backend_options,
                                               check_image_pair, check_option, make_backend)


def test_registry_lists_every_backend_and_builds_each_one_that_needs_no_weights():
    assert available_backends() == tuple(sorted(schema.BACKENDS))
    plain = [name for name, record in schema.BACKENDS.items() if not record.is_raft]
    assert plain  # the CPU backends
    for name in plain:
        backend = make_backend(name)
        assert isinstance(backend, FlowBackend)
        assert backend.name == name and backend.device == 'cpu'
    for name, record in schema.BACKENDS.items():
        if record.is_raft:
            assert 'iterations' in backend_options(name)


def test_unknown_backend_names_the_choices():
    with pytest.raises(ValueError, match=re.escape(f'one of {available_backends()}, got '
                                                   "'no_such_backend'")):
        make_backend('no_such_backend')


def test_unknown_option_names_allowed_ones():
    with pytest.raises(ValueError, match=r"'dis' accepts options .*'patch_size'.*\['patchsize'\]"):
        make_backend('dis', patchsize=8)


def test_axis_hint_reaches_only_backends_that_use_it():
    assert make_backend('sgbm', axis=1).axis == 1
    assert make_backend('sgbm').axis == 0
    make_backend('dis', axis=1)  # ignored, not an error: DIS searches both directions
    with pytest.raises(ValueError, match='axis must be 0, 1 or None, got 2'):
        make_backend('dis', axis=2)


@pytest.mark.parametrize('image1, message', [
    (np.zeros((8, 8), np.uint16), 'image1 must have dtype uint8, got uint16'),
    (np.zeros((8, 8, 4), np.uint8),
     r'image1 must have shape \(H, W\) or \(H, W, 3\), got \(8, 8, 4\)'),
    (np.zeros((8, 9), np.uint8), r'image1 must have the shape of image0 \(8, 8\), got \(8, 9\)'),
    ([[0]], 'image1 must be a numpy.ndarray, got list'),
    (np.zeros((0, 8), np.uint8), r'image1 must be non-empty, got shape \(0, 8\)'),
])
def test_bad_images_are_refused_with_expected_and_actual(image1, message):
    with pytest.raises(ValueError, match=message):
        check_image_pair(np.zeros((8, 8), np.uint8), image1)
    with pytest.raises(ValueError, match=message):
        make_backend('dis')(np.zeros((8, 8), np.uint8), image1)


def test_check_option_converts_and_refuses():
    assert type(check_option('n', np.int64(3), int, 1)) is int
    assert check_option('n', np.int64(3), int, 1) == 3
    assert check_option('x', 2, float, 0.0) == 2.0
    with pytest.raises(ValueError, match='n must be finite and >= 1, got 0'):
        check_option('n', 0, int, 1)
    with pytest.raises(ValueError, match='n must be int, got 2.5'):
        check_option('n', 2.5, int, 1)
    with pytest.raises(ValueError, match='n must be int, got True'):
        check_option('n', True, int, 0)
    with pytest.raises(ValueError, match='x must be finite and >= 0.0, got nan'):
        check_option('x', float('nan'), float, 0.0)
    with pytest.raises(ValueError, match="b must be a bool, got 'yes'"):
        check_option('b', 'yes', bool, False)
