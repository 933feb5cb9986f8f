"""The package's layout: folders by concept, imports that go one way, and the heavy
dependencies (rclpy, torch) only where they belong."""
import ast
from pathlib import Path

import pytest

PACKAGE = 'sphstereo_ros'
#: Units of the package (a top-level module or folder), lowest layer first. A module may
#: import from its own unit and from units of lower layers, never from a higher one.
LAYERS = (
    ('params',),                      # parameter files and ConfigError
    ('geometry',),                    # cameras, rig, ERP grid, triangulation, Kalibr
    ('schema',),                      # every parameter, once
    ('config',),                      # typed configuration parsed from parameters
    ('disparity', 'synthetic'),       # the host disparity path; synthetic data
    ('device',),                      # the torch path
    ('pipelines',),                   # host or device
    ('pipeline_process', 'benchmarking', 'calibration'),
    ('ros',),
    ('cli',),
)
LAYER = {unit: level for level, units in enumerate(LAYERS) for unit in units}
ROS_PACKAGES = ('rclpy', 'rcl_interfaces', 'lifecycle_msgs', 'sensor_msgs', 'stereo_msgs', 'std_msgs',
                'diagnostic_msgs', 'geometry_msgs', 'ament_index_python', 'builtin_interfaces')


def _modules(root: Path) -> dict:
    """module name -> (path, is_package) of every module of the package."""
    out = {}
    for path in sorted((root / PACKAGE).rglob('*.py')):
        parts = list(path.relative_to(root).with_suffix('').parts)
        is_package = parts[-1] == '__init__'
        if is_package:
            parts = parts[:-1]
        out['.'.join(parts)] = (path, is_package)
    return out


def _imports(path: Path, name: str, is_package: bool):
    """``(imported module, top-level?)`` for each import of a module, relative ones
    resolved; ``from X import y`` counts X.y where that is a module."""
    tree = ast.parse(path.read_text())
    top_level = {id(node) for node in tree.body}
    base = name.split('.') if is_package else name.split('.')[:-1]
    for node in ast.walk(tree):
        at_top = id(node) in top_level
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, at_top
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                prefix = base[:len(base) - node.level + 1]
                module = '.'.join(prefix + ([node.module] if node.module else []))
            else:
                module = node.module or ''
            yield module, at_top
            for alias in node.names:
                yield f'{module}.{alias.name}', at_top


@pytest.fixture(scope='module')
def graph(repo_root):
    """module -> [(imported package module, top-level?)], and module -> every import."""
    modules = _modules(repo_root)
    inside, everything = {}, {}
    for name, (path, is_package) in modules.items():
        found = list(_imports(path, name, is_package))
        everything[name] = found
        inside[name] = sorted({(m, top) for m, top in found if m in modules and m != name})
    return modules, inside, everything


def _unit(module: str) -> str:
    parts = module.split('.')
    return parts[1] if len(parts) > 1 else ''


def test_the_top_level_holds_folders_and_at_most_five_modules(repo_root):
    top = repo_root / PACKAGE
    loose = sorted(p.name for p in top.glob('*.py') if p.name != '__init__.py')
    assert len(loose) <= 5, loose
    assert not list(top.rglob('*_torch.py'))
    folders = sorted(p.name for p in top.iterdir() if (p / '__init__.py').is_file())
    assert folders == ['benchmarking', 'calibration', 'cli', 'device', 'disparity',
                       'geometry', 'ros', 'synthetic']
    # every unit of the package has its place in the layers, and every layer exists
    units = {p.stem for p in top.glob('*.py') if p.name != '__init__.py'} | set(folders)
    assert units == set(LAYER), units ^ set(LAYER)


def test_where_a_newcomer_looks_things_up(repo_root):
    """The answers README's "Where things are" gives, as files."""
    top = repo_root / PACKAGE
    assert 'class ErpGrid' in (top / 'geometry' / 'erp.py').read_text()
    assert 'class RaftFlow' in (top / 'disparity' / 'flow' / 'raft.py').read_text()
    from sphstereo_ros import schema
    spec = schema.spec('eacs.consistency_px')
    assert spec.change == 'frame' and 'round-trip tolerance' in spec.description


def test_imports_go_down_the_layers(graph):
    _, inside, _ = graph
    wrong = []
    for module, imported in inside.items():
        for target, _ in imported:
            here, there = _unit(module), _unit(target)
            if here and there and here != there and LAYER[there] >= LAYER[here]:
                wrong.append(f'{module} -> {target}')
    assert not wrong, wrong


def test_no_import_circles(graph):
    """No cycle among the modules' top-level imports (a function's late import of a lower
    layer is allowed by the layer rule above, and could not form a cycle with it)."""
    _, inside, _ = graph
    edges = {m: sorted({t for t, top in imported if top}) for m, imported in inside.items()}
    state, cycles = {}, []

    def visit(node, path):
        state[node] = 'open'
        for nxt in edges.get(node, ()):
            if state.get(nxt) == 'open':
                cycles.append(path[path.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 'done'

    for module in edges:
        if module not in state:
            visit(module, [module])
    assert not cycles, cycles


def test_a_package_import_inside_a_package_is_its_own_submodules(graph):
    """The layer check resolves ``from .x import y``; it must see relative imports at all
    (a check that found no edge could pass for any layout)."""
    _, inside, _ = graph
    assert ('sphstereo_ros.config', True) in inside['sphstereo_ros.disparity.pipeline']
    assert ('sphstereo_ros.schema', True) in inside['sphstereo_ros.disparity.flow.dis']


def test_rclpy_only_in_ros_and_torch_only_in_the_device_path_and_raft(graph):
    _, _, everything = graph
    ros, torch = [], []
    for module, imported in everything.items():
        tops = {m.split('.')[0] for m, _ in imported}
        if tops & set(ROS_PACKAGES) and not module.startswith(f'{PACKAGE}.ros.'):
            ros.append(module)
        in_device = module.startswith(f'{PACKAGE}.device')
        raft = module.startswith(f'{PACKAGE}.disparity.flow.raft')
        if tops & {'torch', 'torchvision'} and not (in_device or raft):
            torch.append(module)
    assert not ros, ros
    assert not torch, torch
    # the scan sees them where they are
    assert {'rclpy'} <= {m.split('.')[0] for m, _ in
                         everything['sphstereo_ros.ros.disparity_node']}
    assert {'torch'} <= {m.split('.')[0] for m, _ in everything['sphstereo_ros.device.eacs']}


def test_the_tests_mirror_the_package(repo_root):
    folders = sorted(p.name for p in (repo_root / 'test').iterdir() if p.is_dir()
                     and not p.name.startswith(('.', '_')))
    assert set(folders) <= {p.name for p in (repo_root / PACKAGE).iterdir() if p.is_dir()}
    assert {'geometry', 'disparity', 'device', 'synthetic', 'ros', 'cli'} <= set(folders)
