"""``sphstereo disparity``: one fisheye pair of files end to end, against ground truth, and
each bad-input error."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from sphstereo_ros.cli import main
from sphstereo_ros.config import pipeline_config
from sphstereo_ros.disparity.pipeline import StereoPipeline, bgr_to_rgb
from sphstereo_ros.geometry.erp import fixed_point_maps, remap
from sphstereo_ros.params import load_params_file
from sphstereo_ros.synthetic.dataset import generate_dataset
from sphstereo_ros.synthetic.reader import Dataset

ERROR_PREFIX = 'sphstereo disparity: error: '


@pytest.fixture(scope='module', params=['left_right', 'top_bottom'])
def dataset(request, tmp_path_factory):
    folder = tmp_path_factory.mktemp('disparity') / request.param
    return generate_dataset(folder, orientation=request.param, frames=2, seed=6,
                            erp_size=(96, 96), fisheye_size=160, photometric='mild',
                            scene='room')


def _args(dataset, out, cam0=None, cam1=None, params=None):
    return ['disparity', '--params', str(params or dataset / 'rig.yaml'),
            '--cam0', str(cam0 or dataset / 'cam0' / '000000.png'),
            '--cam1', str(cam1 or dataset / 'cam1' / '000000.png'), '--out', str(out)]


def _one_error_line(capsys, *fragments):
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(ERROR_PREFIX), lines
    assert all(fragment in lines[0] for fragment in fragments), (fragments, lines[0])


def test_disparity_writes_maps_and_pictures_of_the_pipeline(dataset, tmp_path, capsys):
    out = tmp_path / 'out'
    assert main(_args(dataset, out)) == 0
    assert 'dis: ' in capsys.readouterr().out
    disparity, range_m = np.load(out / 'disparity.npy'), np.load(out / 'range.npy')
    assert disparity.dtype == range_m.dtype == np.float32 and disparity.shape == (96, 96)
    # the same numbers as the library on the same files
    pipeline = StereoPipeline.from_config(pipeline_config(load_params_file(dataset / 'rig.yaml')))
    images = [cv2.imread(str(dataset / f'cam{c}' / '000000.png'), cv2.IMREAD_UNCHANGED)
              for c in (0, 1)]
    result = pipeline(*(bgr_to_rgb(image) for image in images))
    np.testing.assert_array_equal(disparity, result.disparity)
    np.testing.assert_array_equal(range_m, result.range_m)
    for cam, image in enumerate(images):
        erp = remap(image, pipeline.maps, cam, fixed_point=fixed_point_maps(pipeline.maps, cam))
        np.testing.assert_array_equal(cv2.imread(str(out / f'erp{cam}.png')), erp)
    picture = cv2.imread(str(out / 'disparity.png'))
    assert picture.shape == (96, 96, 3)
    assert not picture[~result.valid].any(), 'invalid pixels are black'


def test_disparity_and_range_agree_with_the_ground_truth(dataset, tmp_path):
    assert main(_args(dataset, tmp_path / 'out')) == 0
    disparity = np.load(tmp_path / 'out' / 'disparity.npy')
    range_m = np.load(tmp_path / 'out' / 'range.npy')
    frame = Dataset(dataset).read_frame(0)
    both = np.isfinite(disparity) & np.isfinite(frame.disparity) & ~frame.sky
    assert both.mean() > 0.7
    # measured at 96 x 96 (disparities up to about 13 px): median error 0.085 px
    # (left_right) and 0.077 px (top_bottom); median range error 3.4 % and 2.8 %
    error = np.abs(disparity[both] - frame.disparity[both])
    assert np.median(error) < 0.15
    near = both & np.isfinite(range_m) & (frame.disparity > 2.0)
    relative = np.abs(range_m[near] / frame.range[near] - 1.0)
    assert np.median(relative) < 0.08


def test_missing_and_unreadable_files(dataset, tmp_path, capsys):
    out = tmp_path / 'out'
    assert main(_args(dataset, out, cam0=tmp_path / 'none.png')) == 2
    _one_error_line(capsys, f'--cam0 {tmp_path / "none.png"}: no such file')
    garbage = tmp_path / 'garbage.png'
    garbage.write_bytes(b'\x89PNG but not really')
    assert main(_args(dataset, out, cam1=garbage)) == 2
    _one_error_line(capsys, f'--cam1 {garbage}: not a readable image')
    assert main(_args(dataset, out, params=tmp_path / 'none.yaml')) == 2
    _one_error_line(capsys, f'params file {tmp_path / "none.yaml"}: cannot read it')
    floats = tmp_path / 'floats.tiff'  # right size, but 32-bit float pixels
    cv2.imwrite(str(floats), np.full((160, 160, 3), 0.5, np.float32))
    assert main(_args(dataset, out, cam0=floats)) == 2
    _one_error_line(capsys, f'--cam0 {floats}: float32 pixels; expected an 8- or 16-bit image')
    assert not out.exists(), 'nothing is written when the input is bad'


def test_images_that_do_not_match_the_rig(dataset, tmp_path, capsys):
    small = tmp_path / 'small.png'
    cv2.imwrite(str(small), np.zeros((120, 100, 3), np.uint8))
    assert main(_args(dataset, tmp_path / 'out', cam1=small)) == 2
    _one_error_line(capsys, f'--cam1 {small}: image is 100 x 120, the rig expects 160 x 160')
    grey = tmp_path / 'grey.png'
    cv2.imwrite(str(grey), np.zeros((160, 160), np.uint8))
    assert main(_args(dataset, tmp_path / 'out', cam1=grey)) == 2
    _one_error_line(capsys, f'--cam1 {grey}: has 1 channels, --cam0 has 3')


def test_a_jpeg_declaring_a_huge_size_is_refused_before_it_is_decoded(dataset, tmp_path,
                                                                     capsys):
    """A JPEG of a few kB declaring 30000 x 30000 pixels once took 10.8 s and 5.3 GB
    before it was refused as the wrong size."""
    from test_image_codec import declaring
    ok, data = cv2.imencode('.jpg', np.zeros((160, 160, 3), np.uint8))
    bomb = tmp_path / 'bomb.jpg'
    bomb.write_bytes(declaring(data.tobytes(), 30000, 30000))
    assert main(_args(dataset, tmp_path / 'out', cam0=bomb)) == 2
    _one_error_line(capsys, f'--cam0 {bomb}: jpeg header declares 30000 x 30000 pixels')
    ok, data = cv2.imencode('.jpg', cv2.imread(str(dataset / 'cam0' / '000000.png')))
    cut = tmp_path / 'cut.jpg'  # cut in the middle, its end marker kept
    cut.write_bytes(data.tobytes()[:data.size // 2] + b'\xff\xd9')
    assert main(_args(dataset, tmp_path / 'out', cam0=cut)) == 2
    _one_error_line(capsys, f'--cam0 {cut}: jpeg data the decoder refuses', 'premature end')


def test_raft_without_weights_is_refused_not_run_with_random_weights(dataset, tmp_path,
                                                                      capsys):
    assert main(_args(dataset, tmp_path / 'out') + ['--backend', 'raft_small']) == 2
    _one_error_line(capsys, "flow.backend 'raft_small' needs weights",
                    '--weights on the command line', 'meaningless')
    assert not (tmp_path / 'out').exists()


def test_backend_options_are_checked(dataset, tmp_path, capsys):
    assert main(_args(dataset, tmp_path / 'out') + ['--iterations', '4']) == 2
    _one_error_line(capsys, "--iterations applies to the raft backends, not 'dis'")
    assert main(_args(dataset, tmp_path / 'out') + ['--backend', 'raft_small', '--weights',
                                                    str(tmp_path / 'none.pth')]) == 2
    _one_error_line(capsys, f'{tmp_path / "none.pth"}', 'raft_small', 'does not exist')


def test_the_device_path_writes_the_range_even_when_told_not_to_compute_it(
        dataset, tmp_path, raft_small_weights):
    """``device.compute_range: false`` saves the node work it does not publish; the
    command line writes range.npy, so it asks for the range whatever the file says."""
    params = tmp_path / 'device.yaml'
    params.write_text((dataset / 'rig.yaml').read_text().rstrip('\n') +
                      '\n    pipeline: {path: device}\n    device: {compute_range: false}\n')
    out = tmp_path / 'out'
    assert main(_args(dataset, out, params=params) + [
        '--backend', 'raft_small', '--weights', str(raft_small_weights), '--device', 'cpu',
        '--iterations', '2']) == 0
    disparity, range_m = np.load(out / 'disparity.npy'), np.load(out / 'range.npy')
    assert range_m.shape == disparity.shape == (96, 96)
    assert np.isfinite(range_m).any()
    # the device path computes no confidence: no confidence files
    assert sorted(p.name for p in out.iterdir()) == [
        'disparity.npy', 'disparity.png', 'erp0.png', 'erp1.png', 'range.npy']


def fixed_partial_names(monkeypatch):
    """Partial files named ``.NAME.partial`` (each writer has names of its own otherwise),
    so that a test can put something in one's way."""
    from sphstereo_ros import params
    from sphstereo_ros.cli import common
    def fixed(path):
        path = Path(path)
        return path.with_name(f'.{path.stem}.partial{path.suffix}')
    monkeypatch.setattr(common, 'partial_name', fixed)
    monkeypatch.setattr(params, 'partial_name', fixed)


def test_an_image_on_a_full_disk_is_one_line_of_ours(dataset, tmp_path, capfd, monkeypatch):
    """/dev/full refuses every write with ENOSPC, as a full disk does; the image library
    would print a line of its own ("libpng error: Write Error") before ours."""
    fixed_partial_names(monkeypatch)
    out = tmp_path / 'out'
    out.mkdir()
    (out / '.erp1.partial.png').symlink_to('/dev/full')
    assert main(_args(dataset, out)) == 2
    lines = [line for line in capfd.readouterr().err.splitlines() if line.strip()]
    assert lines == [f'{ERROR_PREFIX}{out / "erp1.png"}: cannot write it (No space left on '
                     'device)'], lines
    assert list(out.iterdir()) == []  # the other partial files and the link removed


def test_an_output_that_cannot_be_written_leaves_none_of_them(dataset, tmp_path, capsys,
                                                              monkeypatch):
    fixed_partial_names(monkeypatch)
    out = tmp_path / 'out'
    out.mkdir()
    (out / 'disparity.npy').write_bytes(b'an earlier result')
    (out / '.range.partial.npy').mkdir()  # range.npy cannot be written
    assert main(_args(dataset, out)) == 2
    _one_error_line(capsys, f'{out / "range.npy"}: cannot write it')
    assert sorted(p.name for p in out.iterdir()) == ['.range.partial.npy', 'disparity.npy']
    assert (out / 'disparity.npy').read_bytes() == b'an earlier result'  # kept, whole
    (out / '.range.partial.npy').rmdir()
    assert main(_args(dataset, out)) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        'confidence.npy', 'confidence.png', 'disparity.npy', 'disparity.png', 'erp0.png',
        'erp1.png', 'range.npy']


def test_a_signal_during_the_renames_waits_for_the_last(tmp_path):
    """``uninterrupted``: SIGINT raised inside the block is delivered after it, so every
    rename of a set happens; the handler in place before the block gets it."""
    import signal
    from sphstereo_ros.cli.common import uninterrupted
    done = []
    with pytest.raises(KeyboardInterrupt):
        with uninterrupted():
            signal.raise_signal(signal.SIGINT)
            done.append('after the signal')  # still inside: not cut here
    assert done == ['after the signal']
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
