"""Install layout that the ament index, `ros2 run` and colcon rely on.

Each build runs on a copy of the package's sources in a temporary folder, so
the checkout gets no build/ or *.egg-info from these tests.
"""
import importlib.metadata
import importlib.util
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory

PACKAGE = 'sphstereo_ros'
EXECUTABLES = ('disparity_node', 'managed_disparity_node', 'sim_node', 'sphstereo')
ROS_EXEC_DEPENDS = {'rclpy', 'sensor_msgs', 'stereo_msgs', 'diagnostic_msgs'}
# What setup.py reads from the checkout; config/ is absent in a clone until it holds a file.
SOURCE_ITEMS = ('setup.py', 'setup.cfg', 'package.xml', 'resource', 'config', PACKAGE)
MARKER = Path('share', 'ament_index', 'resource_index', 'packages', PACKAGE)
PY_DIR = f'python{sys.version_info.major}.{sys.version_info.minor}'
TIMEOUT_S = 120


def _config_files(config_dir):
    """Names of the parameter and DDS profile files that setup.py installs."""
    return sorted(p.name for p in config_dir.glob('*') if p.suffix in ('.yaml', '.xml'))


def _copy_sources(repo_root, dest):
    """Copy the package's build inputs from the checkout into `dest`; return it."""
    skip = shutil.ignore_patterns('__pycache__', '*.pyc', '*.egg-info', 'build')
    dest.mkdir(parents=True)
    for name in SOURCE_ITEMS:
        src = repo_root / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=skip)
        elif src.is_file():
            shutil.copy2(src, dest / name)
    return dest


def _run(cmd, *, cwd, env=None):
    """Run `cmd`, failing the test with its output when it exits non-zero."""
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=TIMEOUT_S, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, (
        f'{cmd} exited {done.returncode}\nstdout:\n{done.stdout}\nstderr:\n{done.stderr}')
    return done


def _ros2_run_executables(prefix):
    """Executables `ros2 run` offers for PACKAGE: files with x bit in <prefix>/lib/PACKAGE."""
    exe_dir = Path(prefix) / 'lib' / PACKAGE
    if not exe_dir.is_dir():
        return set()
    return {p.name for p in exe_dir.iterdir() if p.is_file() and os.access(p, os.X_OK)}


def _site_packages(prefix):
    """Folder of pure-Python modules under an install prefix."""
    return prefix / 'lib' / PY_DIR / 'site-packages'


@pytest.fixture(scope='module')
def fresh_prefix(repo_root, tmp_path_factory):
    """Prefix holding a `setup.py install` of the package, as colcon's ament_python build does.

    No --install-scripts is passed: setup.cfg's [install] section must route the
    console scripts to lib/PACKAGE by itself (pip wheels ignore it, hence setup.py).
    """
    tmp = tmp_path_factory.mktemp('fresh_install')
    src = _copy_sources(repo_root, tmp / 'src')
    prefix, build = tmp / 'prefix', tmp / 'build'
    build.mkdir()
    _run([sys.executable, 'setup.py', 'egg_info', '--egg-base', str(build),
          'build', '--build-base', str(build), 'install', '--prefix', str(prefix),
          '--record', str(build / 'installed.txt'), '--single-version-externally-managed'],
         cwd=src)
    return prefix


def test_venv_install_is_found_through_the_ament_index(repo_root, monkeypatch):
    """bootstrap.sh's install into sys.prefix holds the checkout's manifest and config."""
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join(
        p for p in (sys.prefix, os.environ.get('AMENT_PREFIX_PATH')) if p))
    assert Path(get_package_prefix(PACKAGE)) == Path(sys.prefix), 'run scripts/bootstrap.sh'
    share = Path(get_package_share_directory(PACKAGE))
    assert (share / 'package.xml').read_bytes() == (repo_root / 'package.xml').read_bytes(), (
        'installed package.xml differs from the checkout; run scripts/bootstrap.sh')
    expected = _config_files(repo_root / 'config')
    assert _config_files(share / 'config') == expected
    for name in expected:
        installed = (share / 'config' / name).read_bytes()
        assert installed == (repo_root / 'config' / name).read_bytes(), (
            f'installed config/{name} is stale; run scripts/bootstrap.sh')


def test_venv_offers_every_console_script_where_ros2_run_looks():
    """bootstrap.sh links pip's <venv>/bin scripts into <venv>/lib/PACKAGE for `ros2 run`."""
    prefix = Path(sys.prefix)
    assert _ros2_run_executables(prefix) >= set(EXECUTABLES), 'run scripts/bootstrap.sh'
    for name in EXECUTABLES:
        assert (prefix / 'lib' / PACKAGE / name).resolve() == (prefix / 'bin' / name).resolve()


def test_fresh_install_puts_executables_where_ros2_run_looks(fresh_prefix, monkeypatch):
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(fresh_prefix))
    assert Path(get_package_prefix(PACKAGE)) == fresh_prefix
    assert _ros2_run_executables(fresh_prefix) >= set(EXECUTABLES)
    assert not (fresh_prefix / 'bin').exists(), 'console scripts must not go to <prefix>/bin'
    for name in EXECUTABLES:
        first_line = (fresh_prefix / 'lib' / PACKAGE / name).read_text().splitlines()[0]
        assert first_line == f'#!{sys.executable}'
    assert (fresh_prefix / MARKER).is_file()
    assert (fresh_prefix / 'share' / PACKAGE / 'package.xml').is_file()


def test_fresh_install_holds_every_module_of_the_checkout(repo_root, fresh_prefix):
    """A subpackage without __init__.py is silently left out by find_packages()."""
    def modules(top):
        return {str(p.relative_to(top)) for p in (top / PACKAGE).rglob('*.py')
                if '__pycache__' not in p.parts}
    missing = modules(repo_root) - modules(_site_packages(fresh_prefix))
    assert not missing, f'left out of the install (folder without __init__.py?): {sorted(missing)}'


def test_console_scripts_resolve_in_the_fresh_install(fresh_prefix, tmp_path):
    """Each entry point imports from the installed copy and names a callable."""
    env = dict(os.environ, PYTHONPATH=str(_site_packages(fresh_prefix)))
    probe = (
        'import importlib.metadata as md, sys\n'
        f'dist = md.distribution({PACKAGE!r})\n'
        'eps = {ep.name: ep for ep in dist.entry_points.select(group="console_scripts")}\n'
        'print(dist.locate_file(""))\n'
        'for name in sys.argv[1:]:\n'
        '    assert callable(eps[name].load()), name\n'
    )
    done = _run([sys.executable, '-c', probe, *EXECUTABLES], cwd=tmp_path, env=env)
    assert Path(done.stdout.splitlines()[-1]) == _site_packages(fresh_prefix)
    cli = _run([str(fresh_prefix / 'lib' / PACKAGE / 'sphstereo'), '--help'],
               cwd=tmp_path, env=env)
    assert 'usage' in cli.stdout.lower()


def test_manifest_matches_setup_py(repo_root, fresh_prefix):
    """package.xml: format 3, ament_python, same name and version as setup.py, ROS deps."""
    root = ET.parse(repo_root / 'package.xml').getroot()
    assert root.tag == 'package' and root.get('format') == '3'
    assert root.findtext('export/build_type') == 'ament_python'
    assert root.findtext('buildtool_depend') == 'ament_python'
    egg_info = next(_site_packages(fresh_prefix).glob(f'{PACKAGE}-*.egg-info'))
    metadata = importlib.metadata.PathDistribution(egg_info).metadata
    assert root.findtext('name') == metadata['Name'] == PACKAGE
    assert root.findtext('version') == metadata['Version']
    exec_depends = {e.text for tag in ('exec_depend', 'depend') for e in root.iter(tag)}
    assert ROS_EXEC_DEPENDS <= exec_depends
    assert (repo_root / 'resource' / PACKAGE).is_file()


def _imported_top_names(folder: Path) -> set:
    import ast
    names = set()
    for path in folder.rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {alias.name.split('.')[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split('.')[0])
    return names


def test_every_ros_package_imported_is_declared(repo_root):
    """A ROS package the code imports (one the ament index knows) is an exec_depend of
    package.xml, and one the tests import a test_depend (or exec_depend): rosdep installs
    nothing else."""
    from ament_index_python.packages import get_packages_with_prefixes
    ros_packages = set(get_packages_with_prefixes()) - {PACKAGE}
    root = ET.parse(repo_root / 'package.xml').getroot()
    declared = {tag: {e.text for e in root.iter(tag)} for tag in
                ('exec_depend', 'depend', 'test_depend')}
    run = declared['exec_depend'] | declared['depend']
    code = _imported_top_names(repo_root / PACKAGE) & ros_packages
    tests = _imported_top_names(repo_root / 'test') & ros_packages
    assert {'rclpy', 'std_msgs', 'rcl_interfaces'} <= code, code  # the scan finds them
    assert code <= run, sorted(code - run)
    assert tests <= run | declared['test_depend'], sorted(tests - run - declared['test_depend'])


def _colcon():
    """Path of the colcon executable of this interpreter's environment, or skip."""
    exe = Path(sys.executable).with_name('colcon')
    if importlib.util.find_spec('colcon_core') is None or not exe.is_file():
        pytest.skip(f'colcon-common-extensions is not installed beside {sys.executable}')
    return exe


def test_colcon_builds_the_package(repo_root, tmp_path):
    """`colcon build` in a scratch workspace yields an install colcon users can source."""
    colcon = _colcon()
    _copy_sources(repo_root, tmp_path / 'src' / PACKAGE)
    env = dict(os.environ, COLCON_HOME=str(tmp_path / 'colcon_home'),
               COLCON_LOG_PATH=str(tmp_path / 'log'))
    listed = _run([str(colcon), 'list', '--base-paths', 'src'], cwd=tmp_path, env=env)
    rows = [line.split('\t') for line in listed.stdout.splitlines()]
    assert rows == [[PACKAGE, f'src/{PACKAGE}', '(ros.ament_python)']]
    built = _run([str(colcon), 'build', '--base-paths', 'src', '--event-handlers',
                  'console_direct+', 'desktop_notification-'], cwd=tmp_path, env=env)
    # colcon-ros adds a missing marker or manifest itself, with a warning; ours must not need it.
    assert "doesn't explicitly install" not in built.stdout + built.stderr
    install = tmp_path / 'install' / PACKAGE
    assert _ros2_run_executables(install) >= set(EXECUTABLES)
    assert (install / MARKER).is_file()
    assert (install / 'share' / PACKAGE / 'hook' / 'ament_prefix_path.dsv').is_file()
    config_dir = install / 'share' / PACKAGE / 'config'
    assert _config_files(config_dir) == _config_files(repo_root / 'config')
