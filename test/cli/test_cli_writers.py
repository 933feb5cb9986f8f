"""What the writers do with what is already at their path (docs/node.md, "All or none"): a
regular file is replaced whole, a symbolic link to a file is written through (the link
stays), and a device, a FIFO, a folder or a link to a missing file is refused before any
work, with nothing written; the input params file is never overwritten by calibrate."""
import os

import pytest

from sphstereo_ros import params
from sphstereo_ros.cli import main
from sphstereo_ros.params import output_target, replace_text
from sphstereo_ros.synthetic.dataset import generate_dataset


@pytest.fixture(scope='module')
def dataset(tmp_path_factory):
    return generate_dataset(tmp_path_factory.mktemp('writers') / 'data', frames=1, seed=5,
                            erp_size=(96, 96), fisheye_size=160)


def test_a_link_is_written_through_and_stays_a_link(tmp_path):
    target = tmp_path / 'config' / 'rig.yaml'
    target.parent.mkdir()
    target.write_text('old')
    link = tmp_path / 'rig.yaml'
    link.symlink_to(target)
    replace_text(link, 'new')
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_text() == 'new'
    assert sorted(p.name for p in target.parent.iterdir()) == ['rig.yaml']  # no partial left


@pytest.mark.parametrize('make, words', [
    (lambda p: p.symlink_to(p.parent / 'missing.yaml'), 'a symbolic link to the missing'),
    (lambda p: os.mkfifo(p), 'a FIFO, not a regular file'),
    (lambda p: p.symlink_to('/dev/null'), 'a character device (the target of the link'),
])
def test_what_is_not_a_regular_file_is_refused_and_left_alone(tmp_path, make, words):
    path = tmp_path / 'out.json'
    make(path)
    with pytest.raises(OSError) as caught:
        output_target(path)
    assert words in caught.value.strerror
    with pytest.raises(OSError):
        replace_text(path, 'x')
    assert not (tmp_path / 'missing.yaml').exists()
    assert [p.name for p in tmp_path.iterdir()] == ['out.json']  # no partial left


def test_dev_null_stays_a_device(dataset, tmp_path, capsys):
    """Run as root, --write-params /dev/null once replaced the device with a file."""
    assert os.path.exists('/dev/null')
    for command in (['eval', '--dataset', str(dataset), '--json', '/dev/null'],
                    ['calibrate', '--dataset', str(dataset), '--write-params', '/dev/null']):
        assert main(command) == 2
        err = capsys.readouterr().err
        assert 'a character device, not a regular file; nothing written' in err, err
    assert os.path.exists('/dev/null') and not os.path.isfile('/dev/null')


def test_calibrate_never_writes_over_its_input_params_file(dataset, tmp_path, capsys):
    rig = dataset / 'rig.yaml'
    before = rig.read_text()
    assert main(['calibrate', '--dataset', str(dataset), '--write-params', str(rig)]) == 2
    assert 'is the input params file' in capsys.readouterr().err
    link = tmp_path / 'link.yaml'
    link.symlink_to(rig)
    assert main(['calibrate', '--dataset', str(dataset), '--write-params', str(link)]) == 2
    assert 'is the input params file' in capsys.readouterr().err
    assert rig.read_text() == before


def test_a_params_file_is_written_through_its_link(tmp_path):
    from sphstereo_ros.config import write_params
    from sphstereo_ros.geometry.rig import make_rig
    target = tmp_path / 'share' / 'rig.yaml'
    target.parent.mkdir()
    target.write_text('x: 1\n')
    link = tmp_path / 'rig.yaml'
    link.symlink_to(target)
    write_params(make_rig(fisheye_size=160, erp_size=(64, 64)), link)
    assert link.is_symlink() and 'ros__parameters' in target.read_text()
    assert params.load_params_file(link)['erp.width'] == 64
