"""Recordings (sphstereo_ros.ros.recording, ``sphstereo bag``, ``sphstereo generate
--bag``): real rosbag2 files in both storage formats, read back; the outputs are the
pipeline's bit for bit with the inputs' stamps and frame ids; bad recordings are one
line and leave no OUT."""
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from stereo_msgs.msg import DisparityImage

from sphstereo_ros.cli import main
from sphstereo_ros.params import load_params_file
from sphstereo_ros.ros import conversions
from sphstereo_ros.ros.recording import BagOut, open_reader
from sphstereo_ros.ros.sync import stamp_to_ns
from test_node_support import disparity_pixels, expected_image, pipeline_of

STORAGES = ('mcap', 'sqlite3')


def read_bag(path) -> dict:
    """``{topic: [(bag time, message)]}`` of a rosbag2, deserialised with rclpy."""
    types = {'sensor_msgs/msg/Image': Image, 'sensor_msgs/msg/CompressedImage':
             CompressedImage, 'sensor_msgs/msg/CameraInfo': CameraInfo,
             'stereo_msgs/msg/DisparityImage': DisparityImage}
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TransformStamped
    types['geometry_msgs/msg/TransformStamped'] = TransformStamped
    types['diagnostic_msgs/msg/DiagnosticArray'] = DiagnosticArray
    from sensor_msgs.msg import LaserScan, PointCloud2
    types['sensor_msgs/msg/PointCloud2'] = PointCloud2
    types['sensor_msgs/msg/LaserScan'] = LaserScan
    reader = open_reader(path)
    try:
        out = {}
        for connection, timestamp, data in reader.messages():
            message = deserialize_message(data, types[connection.msgtype])
            out.setdefault(connection.topic, []).append((timestamp, message))
        return out
    finally:
        reader.close()


def raw_messages(path, topic) -> list:
    """``[(bag time, CDR bytes)]`` of ``topic`` as stored."""
    reader = open_reader(path)
    try:
        wanted = [c for c in reader.connections if c.topic == topic]
        return [(t, bytes(data)) for _, t, data in reader.messages(connections=wanted)]
    finally:
        reader.close()


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """A synthetic recording in each storage format, and the params file of its rig."""
    root = tmp_path_factory.mktemp('bags')
    assert main(['generate', '--out', str(root / 'data'), '--frames', '3', '--erp', '96', '96',
                 '--fisheye', '128', '--quiet']) == 0
    bags = {}
    for storage in STORAGES:
        bags[storage] = root / f'in_{storage}'
        assert main(['generate', '--bag', str(bags[storage]), '--storage', storage,
                     '--frames', '3', '--erp', '96', '96', '--fisheye', '128', '--quiet']) == 0
    return root / 'data' / 'rig.yaml', bags


@pytest.mark.parametrize('storage', STORAGES)
def test_a_bag_gives_the_pipelines_disparity_with_the_inputs_stamps(recorded, tmp_path,
                                                                     storage):
    params, bags = recorded
    inputs = read_bag(bags[storage])
    assert sorted(inputs) == ['/cam0/camera_info', '/cam0/image_raw', '/cam1/camera_info',
                              '/cam1/image_raw', '/gt/disparity']
    out = tmp_path / 'out'
    assert main(['bag', str(bags[storage]), '--params', str(params), '--out', str(out),
                 '--storage', storage, '--quiet']) == 0
    assert (out / 'metadata.yaml').is_file()
    assert [p.name for p in tmp_path.iterdir()] == ['out']  # no staging folder left
    got = read_bag(out)
    assert sorted(got) == ['/diagnostics', '/disparity', '/rect_transform']
    # the node's diagnostics on the bag's clock: one array for the 0.2 s recorded
    (time, array), = got['/diagnostics']
    assert time == stamp_to_ns(array.header.stamp) == got['/disparity'][-1][0]
    statuses = {status.name: status for status in array.status}
    output = statuses['disparity_node: disparity output']
    values = {v.key: v.value for v in output.values}
    assert values['Events since startup'] == '3' and 'Pixels valid (%)' in values
    assert float(values['Stage flow mean (s)']) > 0
    pairs = {v.key: v.value for v in statuses['disparity_node: input pairs'].values}
    assert pairs['Pairs matched'] == '3'
    pipeline = pipeline_of(params)
    cams = [inputs['/cam0/image_raw'], inputs['/cam1/image_raw']]
    assert len(got['/disparity']) == len(cams[0]) == 3
    for (time, message), (_, image0), (_, image1) in zip(got['/disparity'], *cams):
        assert message.header.stamp == image0.header.stamp
        assert time == stamp_to_ns(image0.header.stamp)
        assert message.header.frame_id == image0.header.frame_id + '_rect'
        result = pipeline(conversions.image_to_numpy(image0), conversions.image_to_numpy(image1))
        np.testing.assert_array_equal(disparity_pixels(message), expected_image(result))
    (_, transform), = got['/rect_transform']
    assert (transform.header.frame_id, transform.child_frame_id) == (
        'cam0_optical_frame', 'cam0_optical_frame_rect')


def test_the_disparity_is_sphstereo_disparitys_on_the_same_images(recorded, tmp_path):
    params, bags = recorded
    assert main(['bag', str(bags['mcap']), '--params', str(params), '--out',
                 str(tmp_path / 'out'), '--quiet']) == 0
    (_, message), *_ = read_bag(tmp_path / 'out')['/disparity']
    (_, image0), *_ = read_bag(bags['mcap'])['/cam0/image_raw']
    (_, image1), *_ = read_bag(bags['mcap'])['/cam1/image_raw']
    import cv2
    for cam, image in enumerate((image0, image1)):
        cv2.imwrite(str(tmp_path / f'cam{cam}.png'),
                    cv2.cvtColor(conversions.image_to_numpy(image), cv2.COLOR_RGB2BGR))
    assert main(['disparity', '--params', str(params), '--cam0', str(tmp_path / 'cam0.png'),
                 '--cam1', str(tmp_path / 'cam1.png'), '--out', str(tmp_path / 'cli')]) == 0
    expected = np.load(tmp_path / 'cli' / 'disparity.npy')
    pixels = disparity_pixels(message)
    np.testing.assert_array_equal(np.where(np.isfinite(expected), expected, -1.0), pixels)


def test_outputs_the_params_switch_on_and_copied_inputs(recorded, tmp_path):
    params, bags = recorded
    more = tmp_path / 'more.yaml'
    more.write_text(Path(params).read_text().rstrip('\n') +
                    '\n    publish_range: true\n    publish_confidence: true\n'
                    '    publish_points: true\n')
    assert main(['bag', str(bags['sqlite3']), '--params', str(more), '--out',
                 str(tmp_path / 'out'), '--copy-inputs', '--quiet']) == 0
    got = read_bag(tmp_path / 'out')
    assert sorted(got) == ['/cam0/camera_info', '/cam0/image_raw', '/cam1/camera_info',
                           '/cam1/image_raw', '/confidence', '/diagnostics', '/disparity',
                           '/gt/disparity', '/points', '/range', '/rect_transform']
    for topic in ('/cam0/image_raw', '/cam1/image_raw', '/cam0/camera_info',
                  '/gt/disparity'):  # every input, the same bytes at the same times
        assert raw_messages(tmp_path / 'out', topic) == raw_messages(bags['sqlite3'], topic)
    for topic in ('/range', '/confidence'):
        assert [m.header for _, m in got[topic]] == [m.header for _, m in got['/disparity']]
    # the points in cam0's frame, as the node publishes them
    assert [(m.header.stamp, m.header.frame_id) for _, m in got['/points']] == \
        [(m.header.stamp, 'cam0_optical_frame') for _, m in got['/disparity']]


def test_compressed_recordings_give_the_raw_ones_disparity(recorded, tmp_path):
    """PNG bit for bit; JPEG (quality 95) within the codec's error, as the node."""
    params, bags = recorded
    inputs = read_bag(bags['mcap'])
    topics = ['--cam0-topic', '/cam0/image_raw/compressed',
              '--cam1-topic', '/cam1/image_raw/compressed']
    for codec in ('png', 'jpeg'):
        writer = BagOut(tmp_path / codec, 'mcap')
        for cam in (0, 1):
            for time, image in inputs[f'/cam{cam}/image_raw']:
                message = conversions.numpy_to_compressed(conversions.image_to_numpy(image),
                                                          codec, header=image.header)
                writer.write(f'/cam{cam}/image_raw/compressed', message, time)
        writer.commit()
    for name, bag, more in (('raw', bags['mcap'], []), ('png', tmp_path / 'png', topics),
                            ('jpeg', tmp_path / 'jpeg', topics)):
        assert main(['bag', str(bag), '--params', str(params), '--out',
                     str(tmp_path / f'out_{name}'), '--quiet', *more]) == 0
    raw, png, jpeg = (read_bag(tmp_path / f'out_{name}')['/disparity']
                      for name in ('raw', 'png', 'jpeg'))
    assert len(raw) == len(png) == len(jpeg) == 3
    for (t0, a), (t1, b), (t2, c) in zip(raw, png, jpeg):
        assert t0 == t1 == t2 and a.header == b.header == c.header
        expected = disparity_pixels(a)
        np.testing.assert_array_equal(disparity_pixels(b), expected)  # lossless
        lossy = disparity_pixels(c)
        both = (lossy >= 0) & (expected >= 0)
        assert both.sum() > 0.8 * (expected >= 0).sum()
        assert np.median(np.abs(lossy[both] - expected[both])) < 0.1  # the codec's error


def _one_error(capsys, code, expected):
    assert code == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith('sphstereo bag: error: '), lines
    assert expected in lines[0], lines[0]


def test_bad_recordings_are_one_line_and_no_out(recorded, tmp_path, capsys):
    params, bags = recorded
    out = tmp_path / 'out'

    def run(bag, *more):
        return main(['bag', str(bag), '--params', str(params), '--out', str(out), '--quiet',
                     *more])

    _one_error(capsys, run(tmp_path / 'nothing'), 'not a rosbag2 folder')
    (tmp_path / 'empty').mkdir()
    _one_error(capsys, run(tmp_path / 'empty'), 'not a rosbag2 folder (no metadata.yaml)')
    _one_error(capsys, run(bags['mcap'], '--cam0-topic', '/left'),
               '--cam0-topic /left: not in the bag; it has /cam0/camera_info '
               '(sensor_msgs/msg/CameraInfo), /cam0/image_raw (sensor_msgs/msg/Image)')
    _one_error(capsys, run(bags['mcap'], '--cam0-topic', '/cam0/camera_info'),
               '--cam0-topic /cam0/camera_info: a sensor_msgs/msg/CameraInfo topic; expected '
               'sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage')
    # a storage file cut short
    import shutil
    cut = tmp_path / 'cut'
    shutil.copytree(bags['mcap'], cut)
    storage = next(cut.glob('*.mcap'))
    storage.write_bytes(storage.read_bytes()[:len(storage.read_bytes()) // 3])
    code = run(cut)
    _one_error(capsys, code, f'{cut}: ')
    # a storage rosbag2 does not know
    unknown = tmp_path / 'unknown'
    shutil.copytree(bags['mcap'], unknown)
    metadata = (unknown / 'metadata.yaml').read_text()
    assert 'storage_identifier: mcap' in metadata
    (unknown / 'metadata.yaml').write_text(metadata.replace('storage_identifier: mcap',
                                                            'storage_identifier: zip'))
    _one_error(capsys, run(unknown), f'{unknown}: cannot read it')
    # metadata that is not a rosbag2's
    spoilt = tmp_path / 'spoilt'
    shutil.copytree(bags['mcap'], spoilt)
    (spoilt / 'metadata.yaml').write_text('rosbag2_bagfile_information: [1, 2\n')
    _one_error(capsys, run(spoilt), f'{spoilt}: cannot read it')
    # no pair: cam1's stamps 30 ms after cam0's
    shifted = tmp_path / 'shifted'
    writer = BagOut(shifted, 'mcap')
    inputs = read_bag(bags['mcap'])
    for cam in (0, 1):
        for time, image in inputs[f'/cam{cam}/image_raw']:
            if cam:
                image.header.stamp.nanosec += 30_000_000
            writer.write(f'/cam{cam}/image_raw', image, time)
    writer.commit()
    _one_error(capsys, run(shifted), 'no pair found on /cam0/image_raw and /cam1/image_raw '
               'with equal stamps (approximate_sync is false); the nearest stamps of the two '
               'cameras are 30.0 ms apart')
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['cut', 'empty', 'shifted', 'spoilt',
                                                           'unknown']
    # and an OUT that exists is refused before any work
    out.mkdir()
    _one_error(capsys, run(bags['mcap']), f'--out {out}: exists; give a new folder')


def test_the_params_file_is_checked_as_the_node_checks_it(recorded, tmp_path, capsys):
    params, bags = recorded
    bad = tmp_path / 'bad.yaml'
    bad.write_text(Path(params).read_text().rstrip('\n') +
                   '\n    eacs: {confidence_threshold: 3.0}\n')
    code = main(['bag', str(bags['mcap']), '--params', str(bad), '--out',
                 str(tmp_path / 'out'), '--quiet'])
    _one_error(capsys, code, 'eacs.confidence_threshold')
    assert not (tmp_path / 'out').exists()
    assert load_params_file(bad)['eacs.confidence_threshold'] == 3.0
    misspelt = tmp_path / 'misspelt.yaml'
    misspelt.write_text(Path(params).read_text().rstrip('\n') + '\n    publish_rnage: true\n')
    code = main(['bag', str(bags['mcap']), '--params', str(misspelt), '--out',
                 str(tmp_path / 'out'), '--quiet'])
    _one_error(capsys, code, 'publish_rnage: unknown parameter of disparity_node; did you '
               'mean publish_range?')
    assert not (tmp_path / 'out').exists()


def test_the_node_fed_by_a_player_publishes_what_the_bag_gets(recorded, tmp_path):
    """A small player: the bag's camera messages, as recorded, published to a running
    disparity_node; its disparities equal those ``sphstereo bag`` writes, header and
    pixels."""
    from sphstereo_ros.config import rig_from_params
    from test_node_support import Harness, write_small_params
    rig_file, bags = recorded
    params = write_small_params(tmp_path / 'params.yaml', rig_from_params(
        load_params_file(rig_file)))
    assert main(['bag', str(bags['mcap']), '--params', str(params), '--out',
                 str(tmp_path / 'out'), '--quiet']) == 0
    written = read_bag(tmp_path / 'out')['/disparity']
    inputs = read_bag(bags['mcap'])
    harness = Harness(params)
    try:
        for (_, image0), (_, image1), (_, expected) in zip(
                inputs['/cam0/image_raw'], inputs['/cam1/image_raw'], written):
            harness.send(0, image0)
            harness.send(1, image1)
            got = harness.output(stamp_to_ns(image0.header.stamp))
            assert got.header == expected.header
            np.testing.assert_array_equal(disparity_pixels(got), disparity_pixels(expected))
            assert (got.min_disparity, got.max_disparity, got.delta_d) == (
                expected.min_disparity, expected.max_disparity, expected.delta_d)
    finally:
        harness.close()


def test_eval_bag_scores_a_bag_as_eval_dataset_scores_the_same_frames(recorded, tmp_path,
                                                                      capsys):
    import json
    params, bags = recorded
    assert main(['bag', str(bags['mcap']), '--params', str(params), '--out',
                 str(tmp_path / 'out'), '--copy-inputs', '--quiet']) == 0
    assert main(['eval', '--bag', str(tmp_path / 'out'), '--json',
                 str(tmp_path / 'bag.json')]) == 0
    assert main(['eval', '--dataset', str(Path(params).parent), '--json',
                 str(tmp_path / 'dataset.json'), '--quiet']) == 0
    from_bag, from_dataset = (json.loads((tmp_path / f'{name}.json').read_text())
                              for name in ('bag', 'dataset'))
    assert len(from_bag['frames']) == len(from_dataset['frames']) == 3
    for key in ('MAE', 'D1_all', 'density', 'count', 'gt_count'):
        assert [f[key] for f in from_bag['frames']] == [f[key] for f in from_dataset['frames']]
        assert from_bag['mean'][key] == from_dataset['mean'][key]
    capsys.readouterr()
    # without the ground truth: one line
    assert main(['bag', str(bags['mcap']), '--params', str(params), '--out',
                 str(tmp_path / 'bare'), '--quiet']) == 0
    code = main(['eval', '--bag', str(tmp_path / 'bare')])
    assert code == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert lines == [f'sphstereo eval: error: {tmp_path / "bare"}: no /gt/disparity topic; it '
                     'has /diagnostics (diagnostic_msgs/msg/DiagnosticArray), /disparity '
                     '(stereo_msgs/msg/DisparityImage), /rect_transform '
                     '(geometry_msgs/msg/TransformStamped)']


def test_camera_info_is_taken_as_the_node_takes_it(recorded, tmp_path, capsys):
    """With ``use_camera_info`` the bag's CameraInfo intrinsics replace the YAML ones:
    the same ones change nothing, others rebuild the maps (the outputs are then the
    pipeline's of that rig), and a bag without CameraInfo is one line."""
    from sphstereo_ros.config import pipeline_config
    from sphstereo_ros.disparity.pipeline import StereoPipeline
    params, bags = recorded
    with_info = tmp_path / 'info.yaml'
    with_info.write_text(Path(params).read_text().rstrip('\n') + '\n    use_camera_info: true\n')
    for name, source in (('plain', params), ('info', with_info)):
        assert main(['bag', str(bags['mcap']), '--params', str(source), '--out',
                     str(tmp_path / name), '--quiet']) == 0
    plain, same = (read_bag(tmp_path / name)['/disparity'] for name in ('plain', 'info'))
    assert [t for t, _ in plain] == [t for t, _ in same]  # the info comes before the images
    for (_, a), (_, b) in zip(plain, same):
        np.testing.assert_array_equal(disparity_pixels(a), disparity_pixels(b))
    # CameraInfo with a focal length 4 % longer than the YAML's
    inputs = read_bag(bags['mcap'])
    longer = tmp_path / 'longer'
    writer = BagOut(longer, 'mcap')
    for topic in ('/cam0/camera_info', '/cam1/camera_info', '/cam0/image_raw',
                  '/cam1/image_raw'):  # the info first: no pair waits for it
        for time, message in inputs[topic]:
            if topic.endswith('camera_info'):
                message.k[0] *= 1.04
                message.k[4] *= 1.04
                message.p[0], message.p[5] = message.k[0], message.k[4]
            writer.write(topic, message, time)
    writer.commit()
    assert main(['bag', str(longer), '--params', str(with_info), '--out',
                 str(tmp_path / 'rebuilt'), '--quiet']) == 0
    rebuilt = read_bag(tmp_path / 'rebuilt')['/disparity']
    assert len(rebuilt) == 3
    changed = read_bag(longer)  # the CameraInfo as written, focal lengths 4 % longer
    (_, info0), (_, info1) = changed['/cam0/camera_info'][0], changed['/cam1/camera_info'][0]
    config = pipeline_config(load_params_file(params))
    assert info0.k[0] == pytest.approx(1.04 * config.rig.cam0.intrinsics[0])
    cameras = [conversions.camera_from_info(info, fov_deg=c.fov_deg) for info, c in
               ((info0, config.rig.cam0), (info1, config.rig.cam1))]
    expected = StereoPipeline.from_config(config.with_cameras(*cameras))
    for (_, message), (_, image0), (_, image1) in zip(rebuilt, inputs['/cam0/image_raw'],
                                                      inputs['/cam1/image_raw']):
        result = expected(conversions.image_to_numpy(image0), conversions.image_to_numpy(image1))
        np.testing.assert_array_equal(disparity_pixels(message), expected_image(result))
    assert any(not np.array_equal(disparity_pixels(a), disparity_pixels(b))
               for (_, a), (_, b) in zip(rebuilt, plain))
    capsys.readouterr()
    bare = tmp_path / 'bare'
    writer = BagOut(bare, 'mcap')
    for topic in ('/cam0/image_raw', '/cam1/image_raw'):
        for time, message in inputs[topic]:
            writer.write(topic, message, time)
    writer.commit()
    _one_error(capsys, main(['bag', str(bare), '--params', str(with_info), '--out',
                             str(tmp_path / 'none'), '--quiet']),
               'use_camera_info is true but /cam0/camera_info (sensor_msgs/msg/CameraInfo) is '
               'not in the bag; it has /cam0/image_raw')


def test_the_progress_line_says_pairs_rate_and_time_left(capsys):
    from sphstereo_ros.cli.bag import _progress
    ticks = iter([100.0, 104.0])  # the start, then 4 s later
    report = _progress(False, force=True, clock=lambda: next(ticks))
    report(250, 1000, 20)  # a quarter of the recording, 20 pairs in 4 s
    assert capsys.readouterr().err == '\r[######------------------] 20 pairs, 5.0/s, 12 s left'
    assert _progress(True, force=True) is None


def test_ctrl_c_leaves_no_out_and_says_how_far_it_got(recorded, tmp_path):
    """SIGINT while ``sphstereo bag`` works on a long recording (the 3 pairs again and
    again, 0.1 s apart): exit 130, its lines, nothing of OUT."""
    import signal
    import subprocess
    import time
    from test_node_process import console_script
    params, bags = recorded
    inputs = read_bag(bags['mcap'])
    long = tmp_path / 'long'
    writer = BagOut(long, 'mcap')
    for repeat in range(150):
        for cam in (0, 1):
            for index, (_, image) in enumerate(inputs[f'/cam{cam}/image_raw']):
                stamp_ns = 10**12 + (3 * repeat + index) * 10**8
                image.header.stamp.sec, image.header.stamp.nanosec = divmod(stamp_ns, 10**9)
                writer.write(f'/cam{cam}/image_raw', image, stamp_ns)
    writer.commit()
    out = tmp_path / 'out'
    process = subprocess.Popen([str(console_script('sphstereo')), 'bag', str(long),
                                '--params', str(params), '--out', str(out), '--quiet'],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               stdin=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not any(p.name.startswith('.out.') for p in tmp_path.iterdir()):
        assert process.poll() is None and time.monotonic() < deadline
        time.sleep(0.01)
    time.sleep(0.5)  # working on the pairs
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    lines = [line for line in err.splitlines() if line.strip()]
    assert process.returncode == 130, err
    assert lines[-1] == 'sphstereo bag: interrupted', lines
    assert lines[-2].endswith(f'pairs done; nothing written to {out}'), lines
    assert 0 < int(lines[-2].split()[0]) < 450
    assert sorted(p.name for p in tmp_path.iterdir()) == ['long']  # no OUT, no staging


def test_a_bag_gets_the_views_the_scan_and_the_lighter_cloud(recorded, tmp_path):
    """The outputs for the rest of a stack go into OUT as the node publishes them: each
    view's depth, CameraInfo and transform, the scan and its transform, the strided
    coloured cloud; the depth is the view of the pipeline's range."""
    import yaml
    from sphstereo_ros.config import node_config
    from sphstereo_ros.geometry.views import view_depth, view_maps
    rig_params, bags = recorded
    document = yaml.safe_load(rig_params.read_text())
    section = document[next(iter(document))]['ros__parameters']
    extra = {'publish_scan': True, 'publish_points': True,
             'points': {'stride': 2, 'color': True},
             'views': {'names': ['front'], 'front': {'width': 32, 'height': 24}}}
    section.update(extra)
    params = tmp_path / 'stack.yaml'
    params.write_text(yaml.safe_dump(document))
    out = tmp_path / 'out'
    assert main(['bag', str(bags['mcap']), '--params', str(params), '--out', str(out),
                 '--quiet']) == 0
    got = read_bag(out)
    for topic in ('/views/front/depth', '/views/front/camera_info', '/scan', '/points'):
        assert len(got[topic]) == 3, topic
    assert len(got['/views/front/transform']) == 1 and len(got['/scan/transform']) == 1
    cloud = got['/points'][0][1]
    assert (cloud.height, cloud.width) == (48, 48) and cloud.fields[-1].name == 'rgb'
    inputs = read_bag(bags['mcap'])
    images = [conversions.image_to_numpy(inputs[f'/cam{c}/image_raw'][0][1], want='rgb')
              for c in (0, 1)]
    pipeline = pipeline_of(rig_params)
    result = pipeline(*images)
    settings = node_config(load_params_file(params))
    maps = view_maps(settings.view_list[0], pipeline.rig.erp, pipeline.rig.R_rect0,
                     pipeline.maps.valid)
    np.testing.assert_array_equal(conversions.image_to_numpy(got['/views/front/depth'][0][1]),
                                  view_depth(result.range_m, maps))
