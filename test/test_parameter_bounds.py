"""Every parameter is checked the same way by the node and by the command line: numbers
outside the schema's range, and keys that nothing reads, are refused with one line."""
import math

import pytest
import yaml

from sphstereo_ros import schema
from sphstereo_ros.cli import main as cli_main
from sphstereo_ros.ros import disparity_node
from test_node_support import small_rig, write_small_params

NUMERIC = [s for s in schema.SPECS if s.kind in ('int', 'float')]


def outside(spec: schema.Spec, side: str = 'above'):
    """A value just above or just below the range of ``spec`` (every number of the schema
    has both ends)."""
    if side == 'above':
        if spec.kind == 'int':
            return int(spec.high) + 1
        return float(spec.high) + max(1e-3, abs(spec.high) * 1e-3)
    if spec.kind == 'int':
        return int(spec.low) - 1
    if spec.low_open:
        return float(spec.low)
    return float(spec.low) - max(1e-3, abs(spec.low) * 1e-3)


def _lines(text: str) -> list:
    return [line for line in text.splitlines() if line.strip()]


def run_node(capfd, *arguments) -> tuple:
    """``disparity_node``'s console-script entry in this process: (exit code, lines)."""
    capfd.readouterr()
    code = disparity_node.main(['--ros-args', *arguments])
    out = capfd.readouterr()
    return code, _lines(out.out + out.err)


def run_cli(capfd, *arguments) -> tuple:
    capfd.readouterr()
    code = cli_main(list(arguments))
    out = capfd.readouterr()
    return code, _lines(out.out + out.err)


@pytest.fixture(scope='module')
def rig_files(tmp_path_factory):
    """A small rig's params file and a rendered pair for it."""
    import cv2

    from test_node_support import render
    folder = tmp_path_factory.mktemp('bounds')
    rig = small_rig()
    path = write_small_params(folder / 'rig.yaml', rig)
    images = []
    for cam, image in enumerate(render(rig)):
        images.append(folder / f'cam{cam}.png')
        cv2.imwrite(str(images[-1]), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    return path, images


def test_every_number_has_a_documented_range():
    for spec in NUMERIC:
        assert spec.low is not None and spec.high is not None, spec.name
        assert math.isfinite(spec.low) and math.isfinite(spec.high), spec.name
        assert spec.low < spec.high, spec.name
        assert f'<= {spec.high:g}' in spec.allowed, spec.name


@pytest.mark.parametrize('side', ['above', 'below'])
@pytest.mark.parametrize('spec', NUMERIC, ids=[s.name for s in NUMERIC])
def test_a_number_just_outside_its_range_is_refused_by_node_and_cli(spec, side, rig_files,
                                                                   capfd, tmp_path):
    path, (cam0, cam1) = rig_files
    value = outside(spec, side)
    code, lines = run_node(capfd, '--params-file', str(path), '-p', f'{spec.name}:={value}')
    assert code == 1 and len(lines) == 1, (code, lines)
    assert f'parameter {spec.name}: got {value!r}' in lines[0], lines[0]
    # the command line, with the same value in a params file
    changed = with_value(path, tmp_path / 'changed.yaml', spec.name, value)
    code, lines = run_cli(capfd, 'disparity', '--params', str(changed), '--cam0', str(cam0),
                          '--cam1', str(cam1), '--out', str(tmp_path / 'out'))
    assert code == 2 and len(lines) == 1, (code, lines)
    assert f'{spec.name}: got {value!r}' in lines[0], lines[0]
    assert not (tmp_path / 'out').exists()


def with_value(path, out, name: str, value):
    """A copy of the params file ``path`` at ``out`` with the dotted ``name`` set to
    ``value`` (a mapping value makes a nested section)."""
    document = yaml.safe_load(path.read_text())
    node = document['disparity_node']['ros__parameters']
    *parents, leaf = name.split('.')
    for part in parents:
        node = node.setdefault(part, {})
    node[leaf] = value
    out.write_text(yaml.safe_dump(document))
    return out


@pytest.mark.parametrize('name, value, message', [
    ('flow.backnd', 'sgbm', 'flow.backnd: unknown parameter; known are flow.backend'),
    ('pipeline.paht', 'host', 'pipeline.paht: unknown parameter'),
    ('cam0.focal', 300.0, 'cam0.focal: unknown parameter; the cam0.* keys are'),
    ('erp.alpha_range_deg', {'min': -45, 'max': 45},
     'erp.alpha_range_deg.max: unknown parameter; the erp.* keys are'),  # not a list
    ('flow.raft.iteration', 4, 'flow.raft.iteration: unknown parameter; the flow.raft.*'),
    ('use_camera_inf', True, 'use_camera_inf: unknown parameter of disparity_node; did you '
                             'mean use_camera_info?'),
])
def test_the_node_refuses_what_the_cli_refuses(name, value, message, rig_files, capfd,
                                               tmp_path):
    path, (cam0, cam1) = rig_files
    changed = with_value(path, tmp_path / 'changed.yaml', name, value)
    code, lines = run_node(capfd, '--params-file', str(changed))
    assert code == 1 and len(lines) == 1 and message in lines[0], (code, lines)
    if 'disparity_node' not in message:  # the node's own keys are nothing to the CLI
        code, lines = run_cli(capfd, 'disparity', '--params', str(changed), '--cam0',
                              str(cam0), '--cam1', str(cam1), '--out', str(tmp_path / 'o'))
        assert code == 2 and len(lines) == 1 and message in lines[0], (code, lines)


def test_ros_own_parameters_and_the_node_s_are_accepted(rig_files):
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    path, _ = rig_files
    context = Context()
    import rclpy
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(path), '-p',
                                      'use_sim_time:=false', '-p',
                                      'qos_overrides./disparity.publisher.depth:=1'])
    try:
        node = disparity_node.DisparityNode(context=context, parameter_overrides=[
            Parameter('queue_size', value=100)])
        try:
            assert node._settings.queue_size == 100
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_descriptors_carry_the_ranges():
    from sphstereo_ros.ros.node_params import descriptor
    queue = descriptor(schema.spec('queue_size'))
    assert (queue.integer_range[0].from_value, queue.integer_range[0].to_value) == (1, 100)
    blur = descriptor(schema.spec('flow.dis.blur_sigma'))
    assert blur.floating_point_range[0].to_value == 5.0
    assert 'frame; px' in blur.description
    assert not descriptor(schema.spec('rig.rotation')).floating_point_range


def test_an_erp_grid_over_the_memory_budget_is_refused_before_anything_is_allocated(
        rig_files, capfd, tmp_path):
    from sphstereo_ros.geometry.rig import ERP_MEMORY_BUDGET_MB, erp_memory_mb
    assert erp_memory_mb(8000, 8000) > ERP_MEMORY_BUDGET_MB > erp_memory_mb(4000, 4000)
    path, (cam0, cam1) = rig_files
    big = with_value(path, tmp_path / 'big.yaml', 'erp', {'width': 8000, 'height': 8000})
    code, lines = run_cli(capfd, 'rectify', '--params', str(big), '--cam0', str(cam0),
                          '--cam1', str(cam1), '--out', str(tmp_path / 'out'))
    assert code == 2 and len(lines) == 1, (code, lines)
    assert '8000 x 8000 needs about 17.9 GiB' in lines[0] and 'erp.width' in lines[0]
    assert not (tmp_path / 'out').exists()  # no empty output folder either
    code, lines = run_cli(capfd, 'bench', '--erp', '100000', '--backend', 'dis')
    assert code == 2 and len(lines) == 1 and 'GiB' in lines[0], (code, lines)
    code, lines = run_node(capfd, '--params-file', str(big))
    assert code == 1 and len(lines) == 1 and '17.9 GiB' in lines[0], (code, lines)


def test_an_erp_grid_too_small_for_the_backend_names_the_grid(rig_files, capfd, tmp_path):
    path, (cam0, cam1) = rig_files
    tiny = with_value(path, tmp_path / 'tiny.yaml', 'erp', {'width': 8, 'height': 8})
    message = ("erp.width x erp.height: 8 x 8 is too small for flow backend 'dis' as set "
               '(dis with patch_size 8 needs images of at least 16x16 pixels, got 8x8)')
    code, lines = run_cli(capfd, 'disparity', '--params', str(tiny), '--cam0', str(cam0),
                          '--cam1', str(cam1), '--out', str(tmp_path / 'out'))
    assert code == 2 and lines == [f'sphstereo disparity: error: {message}'], (code, lines)
    code, lines = run_node(capfd, '--params-file', str(tiny))
    assert code == 1 and len(lines) == 1 and lines[0].endswith(message), (code, lines)
