"""Dataset folders: write/read round trip, determinism, reader errors, benchmarks."""
import shutil

import numpy as np
import pytest

from sphstereo_ros.synthetic import dataset
from sphstereo_ros.synthetic.benchmark import BENCHMARKS, benchmark_dataset
from sphstereo_ros.synthetic.dataset import (frame_seed, generate_dataset, photometric_pair,
                                             write_dataset)
from sphstereo_ros.synthetic.groundtruth import compute_ground_truth
from sphstereo_ros.synthetic.reader import Dataset, DatasetError
from sphstereo_ros.synthetic.render import render_pair
from sphstereo_ros.synthetic.scenes import make_scene

SMALL = {'erp_size': (96, 80), 'fisheye_size': 160}


def files_of(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob('*'))
            if p.is_file()}


@pytest.fixture(scope='module')
def small_dataset(tmp_path_factory):
    folder = tmp_path_factory.mktemp('synthetic') / 'data'
    generate_dataset(folder, orientation='top_bottom', frames=3, seed=2, photometric='mild',
                     misalignment_deg=(0.5, 1.0, -1.0), **SMALL)
    return folder


def test_round_trip_gives_back_what_was_rendered(small_dataset):
    data = Dataset(small_dataset)
    assert len(data) == 3 and data.names == ['000000', '000001', '000002']
    rig = data.rig
    assert rig.orientation == 'top_bottom' and (rig.erp.width, rig.erp.height) == (96, 80)
    assert rig.cam0.width == 160 and rig.baseline == pytest.approx(0.25)
    assert [f['scene'] for f in data.meta['frames']] == ['room', 'outdoor', 'lowtex']
    centres = np.stack([np.zeros(3), rig.cam1_centre])
    for index, kind in ((0, 'room'), (1, 'outdoor')):
        frame = data.read_frame(index)
        seed = frame_seed(2, index)
        assert data.meta['frames'][index]['seed'] == seed
        scene = make_scene(kind, seed, camera_centres=centres)
        image0, image1 = render_pair(scene, rig, photometric=photometric_pair('mild', 2, index),
                                     seed=seed)
        np.testing.assert_array_equal(frame.image0, image0)
        np.testing.assert_array_equal(frame.image1, image1)
        gt = compute_ground_truth(scene, rig)
        np.testing.assert_array_equal(frame.disparity, gt.disparity.astype(np.float32))
        np.testing.assert_array_equal(frame.range, gt.range.astype(np.float32))
        for name in ('occluded', 'in_fov', 'sky'):
            np.testing.assert_array_equal(getattr(frame, name), getattr(gt, name))
    outdoor = data.read_frame(1)
    assert outdoor.sky.any() and np.isposinf(outdoor.range[outdoor.sky]).all()
    assert frame.disparity.dtype == np.float32 and frame.image0.dtype == np.uint8


def test_same_arguments_same_bytes_other_seed_other_frames(tmp_path):
    arguments = {'frames': 2, 'seed': 9, 'photometric': 'strong', **SMALL}
    first = files_of(generate_dataset(tmp_path / 'a', **arguments))
    again = files_of(generate_dataset(tmp_path / 'b', **arguments))
    assert first.keys() == again.keys() and len(first) == 2 * 7 + 2
    assert all(first[name] == again[name] for name in first)
    other = files_of(generate_dataset(tmp_path / 'c', **{**arguments, 'seed': 10}))
    for name in ('cam0/000000.png', 'cam1/000001.png', 'gt_disparity/000000.npy'):
        path = next(p for p in first if str(p) == name)
        assert first[path] != other[path]


def test_photometric_presets_differ_between_cameras():
    plain0, plain1 = photometric_pair('none', 0, 0)
    assert plain0 == plain1 and plain0.gain == 1.0 and plain0.noise_sigma == 0.0
    mild0, mild1 = photometric_pair('mild', 0, 0)
    assert mild0.gain == 1.0 and mild1.gain != 1.0 and mild1.noise_sigma > 0.0
    assert photometric_pair('mild', 0, 1) != photometric_pair('mild', 0, 0)


def test_reader_names_what_is_missing(small_dataset, tmp_path):
    import shutil
    with pytest.raises(DatasetError, match='not a directory'):
        Dataset(tmp_path / 'nowhere')
    broken = tmp_path / 'broken'
    shutil.copytree(small_dataset, broken)
    (broken / 'gt_range' / '000001.npy').unlink()
    with pytest.raises(DatasetError, match=r'gt_range: 1 of the frames in cam0/ have no file '
                                           r'here, e.g. 000001\.npy'):
        Dataset(broken)
    shutil.rmtree(broken / 'cam1')
    with pytest.raises(DatasetError, match='missing folder cam1/'):
        Dataset(broken)
    (broken / 'rig.yaml').write_text('disparity_node:\n  ros__parameters:\n'
                                     '    rig: {orientation: left_right}\n')
    with pytest.raises(DatasetError, match=r'rig\.yaml: cam0\.model: missing'):
        Dataset(broken)
    (broken / 'rig.yaml').unlink()
    with pytest.raises(DatasetError, match='missing rig.yaml'):
        Dataset(broken)
    wrong = tmp_path / 'wrong'
    shutil.copytree(small_dataset, wrong)
    np.save(wrong / 'gt_disparity' / '000002.npy', np.zeros((80, 95), np.float32))
    data = Dataset(wrong)
    with pytest.raises(DatasetError, match=r'000002\.npy: expected float32 \(80, 96\)'):
        data.read_frame(2)
    with pytest.raises(IndexError, match='index'):
        data.read_frame(3)


def test_writer_refuses_bad_arguments(small_dataset, tmp_path):
    rig = Dataset(small_dataset).rig
    with pytest.raises(ValueError, match='out_dir'):
        write_dataset(small_dataset, rig, frames=1, seed=0)
    for arguments, message in (({'frames': 0, 'seed': 0}, 'frames'),
                               ({'frames': 1, 'seed': -2}, 'seed'),
                               ({'frames': 1, 'seed': 0, 'scene': 'cave'}, 'scene'),
                               ({'frames': 1, 'seed': 0, 'photometric': 'wild'}, 'photometric')):
        with pytest.raises(ValueError, match=message):
            write_dataset(tmp_path / 'new', rig, **arguments)
    assert not (tmp_path / 'new').exists()


def test_an_interrupted_write_leaves_nothing_behind(small_dataset, tmp_path):
    rig = Dataset(small_dataset).rig

    def interrupt(done, total):
        if done == 1:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        write_dataset(tmp_path / 'new', rig, frames=2, seed=0, supersampling=np.int64(1),
                      progress=interrupt)
    assert list(tmp_path.iterdir()) == [], 'no dataset and no hidden partial folder'
    # numpy integers are fine all the way to dataset.yaml; an empty target folder too
    (tmp_path / 'empty').mkdir()
    folder = write_dataset(tmp_path / 'empty', rig, frames=1, seed=0,
                           supersampling=np.int64(1))
    assert len(Dataset(folder)) == 1 and Dataset(folder).meta['supersampling'] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ['empty']


def test_reader_refuses_frames_of_another_run_but_takes_a_subset(small_dataset, tmp_path):
    import shutil
    mixed = tmp_path / 'mixed'
    shutil.copytree(small_dataset, mixed)
    for folder in ('cam0', 'cam1', 'occlusion', 'in_fov', 'sky'):
        shutil.copy(mixed / folder / '000002.png', mixed / folder / '000009.png')
    for folder in ('gt_disparity', 'gt_range'):
        shutil.copy(mixed / folder / '000002.npy', mixed / folder / '000009.npy')
    with pytest.raises(DatasetError, match=r"1 frame\(s\) that dataset.yaml does not list, "
                                           r'e.g. 000009'):
        Dataset(mixed)
    subset = tmp_path / 'subset'
    shutil.copytree(small_dataset, subset)
    for folder in ('cam0', 'cam1', 'occlusion', 'in_fov', 'sky'):
        (subset / folder / '000001.png').unlink()
    for folder in ('gt_disparity', 'gt_range'):
        (subset / folder / '000001.npy').unlink()
    assert Dataset(subset).names == ['000000', '000002']


def test_standard_benchmarks_cover_both_orientations_and_sizes():
    specs = [s for s in BENCHMARKS.values() if s['scene'] == 'mixed']
    for orientation in ('left_right', 'top_bottom'):
        sizes = {s['erp_size'] for s in specs if s['orientation'] == orientation}
        assert sizes == {(512, 512), (1600, 1600)}
    assert all(s['frames'] >= 8 for s in specs)
    near = [s for s in BENCHMARKS.values() if s['scene'] == 'near']
    assert sorted(s['orientation'] for s in near) == ['left_right', 'top_bottom']
    assert all(s['frames'] >= 6 and s['erp_size'] == (512, 512) for s in near)


def test_benchmark_is_generated_once_and_again_when_the_generator_changes(
        tmp_path, monkeypatch):
    monkeypatch.setitem(BENCHMARKS, 'tiny', {'orientation': 'left_right', 'frames': 1,
                                             'seed': 1, 'scene': 'room', **SMALL})
    folder = benchmark_dataset('tiny', cache_dir=tmp_path)
    assert folder == tmp_path / 'tiny' and len(Dataset(folder)) == 1
    marker = folder / 'marker'
    marker.write_text('kept while the stamp matches')
    assert benchmark_dataset('tiny', cache_dir=tmp_path) == folder and marker.exists()
    monkeypatch.setattr(dataset, 'GENERATOR_VERSION', dataset.GENERATOR_VERSION + 1)
    assert benchmark_dataset('tiny', cache_dir=tmp_path) == folder
    assert not marker.exists() and len(Dataset(folder)) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ['tiny']  # no staging left
    with pytest.raises(ValueError, match='name'):
        benchmark_dataset('nonexistent', cache_dir=tmp_path)


@pytest.mark.parametrize('content', [None, '', 'name: another\nstamp: x\n', '[1, 2]', ': bad'])
def test_a_benchmark_folder_that_is_not_ours_is_never_deleted(tmp_path, monkeypatch, content):
    monkeypatch.setitem(BENCHMARKS, 'tiny', {'orientation': 'left_right', 'frames': 1,
                                             'seed': 1, 'scene': 'room', **SMALL})
    folder = tmp_path / 'tiny'
    folder.mkdir()
    (folder / 'mydata.txt').write_text('a user file')
    if content is not None:
        (folder / 'benchmark.yaml').write_text(content)
    with pytest.raises(ValueError, match='exists and is not a copy of benchmark'):
        benchmark_dataset('tiny', cache_dir=tmp_path)
    assert (folder / 'mydata.txt').read_text() == 'a user file'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['tiny']  # no staging left
    (folder / 'mydata.txt').unlink()
    if content is not None:
        (folder / 'benchmark.yaml').unlink()
    assert len(Dataset(benchmark_dataset('tiny', cache_dir=tmp_path))) == 1  # empty: ours


def test_a_frame_cam0_lost_is_an_error_not_a_smaller_dataset(small_dataset, tmp_path):
    broken = tmp_path / 'lost'
    shutil.copytree(small_dataset, broken)
    (broken / 'cam0' / '000000.png').rename(broken / 'cam0' / '000000.PNG')
    with pytest.raises(DatasetError, match=r'cam1: 1 frame\(s\) have no cam0 image, e.g. '
                                           r'000000.png'):
        Dataset(broken)


@pytest.mark.parametrize('text, message', [
    ('- 1\n- 2\n', 'expected a mapping, got list'),
    ('frames: [\n', 'cannot read it'),
    (b'\xff\xfe', 'cannot read it'),
])
def test_a_bad_dataset_yaml_is_named(small_dataset, tmp_path, text, message):
    broken = tmp_path / 'meta'
    shutil.copytree(small_dataset, broken)
    path = broken / 'dataset.yaml'
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(DatasetError, match=f'{path}: {message}'):
        Dataset(broken)
    path.write_text('')  # empty: as if there were none
    assert len(Dataset(broken)) == len(Dataset(small_dataset))


@pytest.mark.parametrize('content, message', [
    (b'', 'not a readable .npy array'), (b'\x93NUMPY garbage', 'not a readable .npy array'),
    (None, r'expected float32 \(80, 96\), got object \(1,\)'),  # pickled: never loaded
])
def test_a_corrupt_ground_truth_file_is_named(small_dataset, tmp_path, content, message):
    broken = tmp_path / 'npy'
    shutil.copytree(small_dataset, broken)
    path = broken / 'gt_disparity' / '000000.npy'
    if content is None:
        np.save(path, np.array([{'a': 1}], dtype=object), allow_pickle=True)  # pickled
    else:
        path.write_bytes(content)
    with pytest.raises(DatasetError, match=f'{path}: {message}'):
        Dataset(broken).read_frame(0)


def crafted_npy(path, shape) -> None:
    """A .npy file of 128 bytes whose header declares float32 ``shape``: no data."""
    header = "{'descr': '<f4', 'fortran_order': False, 'shape': %r, }" % (tuple(shape),)
    header = header.ljust(128 - 10 - 1) + '\n'
    path.write_bytes(b'\x93NUMPY\x01\x00' + len(header).to_bytes(2, 'little')
                     + header.encode('latin1'))
    assert path.stat().st_size == 128


def test_a_header_declaring_a_huge_array_is_refused_before_loading(small_dataset, tmp_path):
    broken = tmp_path / 'huge'
    shutil.copytree(small_dataset, broken)
    path = broken / 'gt_disparity' / '000000.npy'
    crafted_npy(path, (100000, 100000))  # 37 GB if it were loaded
    with pytest.raises(DatasetError, match=r'expected float32 \(80, 96\), got float32 '
                                           r'\(100000, 100000\)'):
        Dataset(broken).read_frame(0)
    from sphstereo_ros.cli import main
    assert main(['eval', '--dataset', str(broken), '--quiet']) == 2
