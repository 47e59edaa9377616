"""Packaging: what colcon and pip make of the weld_automation package.

- colcon, run in the repository root, finds both packages (colcon_defaults.yaml
  names weld_interfaces/, which colcon would not enter below a package.xml);
- a colcon build/install of the Python package lays out every node under
  ``lib/weld_automation/`` and the ament index marker where ``ros2 run``
  looks (``share/ament_index/resource_index/packages/weld_automation``);
- pip's install (``make`` runs ``pip install -e .``) gives the same nodes as
  console scripts in the environment's ``bin/``.

The colcon build takes a few seconds (the interfaces package is not rebuilt
here: ``make`` builds it into the venv, see docs/SETUP.md).
"""
import configparser
import importlib.metadata
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# ``ros2 run weld_automation NAME`` / ``.venv/bin/NAME``: the package's contract.
NODES = {
    'weld': 'weld_bringup.cli:main',
    'sim_cell': 'weld_sim.sim_cell_node:main',
    'rsi_bridge': 'weld_rsi_bridge.rsi_bridge_node:main',
    'welder_io': 'weld_rsi_bridge.welder_io_node:main',
    'qr_localizer': 'weld_localization.qr_localizer_node:main',
    'touch_sensing': 'weld_localization.touch_sensing_node:main',
    'angle_compensation': 'weld_localization.angle_compensation_node:main',
    'laser_profiler': 'weld_laser.laser_profiler_node:main',
    'multipass_planner': 'weld_scheduler.multipass_planner_node:main',
    'sequencer': 'weld_bringup.sequencer_node:main',
    'talker': 'weld_bringup.talker_node:main',
}


def _colcon():
    exe = Path(sys.executable).with_name('colcon')
    if not exe.exists():
        found = shutil.which('colcon')
        assert found, 'colcon not installed: run `make test` (requirements.txt pins it)'
        exe = Path(found)
    return str(exe)


def _run(cmd, cwd, timeout=180):
    env = dict(os.environ)
    for key in ('COLCON_DEFAULTS_FILE', 'COLCON_HOME', 'AMENT_PREFIX_PATH', 'CMAKE_PREFIX_PATH'):
        env.pop(key, None)
    env['COLCON_HOME'] = str(Path(cwd) / '.colcon_home')   # no user defaults.yaml
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, (
        f'{" ".join(cmd)} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}')
    return proc.stdout


def _source_packages():
    return sorted(p.name for p in REPO.glob('weld_*')
                  if p.is_dir() and (p / '__init__.py').exists())


def test_package_xml_is_format_3_ament_python_and_matches_setup_py():
    root = ET.parse(REPO / 'package.xml').getroot()
    assert root.tag == 'package' and root.get('format') == '3'
    assert root.findtext('name') == 'weld_automation'
    assert root.find('export').findtext('build_type') == 'ament_python'
    exec_deps = {e.text for e in root.findall('exec_depend')} | {
        e.text for e in root.findall('depend')}
    for dep in ('rclpy', 'std_msgs', 'std_srvs', 'geometry_msgs', 'sensor_msgs', 'nav_msgs',
                'visualization_msgs', 'rosgraph_msgs', 'builtin_interfaces', 'action_msgs',
                'weld_interfaces', 'python3-numpy', 'python3-scipy', 'python3-opencv',
                'python3-yaml'):
        assert dep in exec_deps, dep
    assert 'python3-pytest' in {e.text for e in root.findall('test_depend')}
    assert (REPO / 'resource' / 'weld_automation').is_file()

    cfg = configparser.ConfigParser()
    cfg.read(REPO / 'setup.cfg')
    assert cfg['develop']['script_dir'] == '$base/lib/weld_automation'
    assert cfg['install']['install_scripts'] == '$base/lib/weld_automation'

    iroot = ET.parse(REPO / 'weld_interfaces' / 'package.xml').getroot()
    assert iroot.get('format') == '3'
    assert iroot.findtext('member_of_group') == 'rosidl_interface_packages'
    assert iroot.find('export').findtext('build_type') == 'ament_cmake'


@pytest.mark.slow
def test_colcon_in_the_repository_root_finds_both_packages(tmp_path):
    out = _run([_colcon(), '--log-base', str(tmp_path / 'log'), 'list'], cwd=REPO)
    found = {line.split()[0]: line.split()[-1] for line in out.splitlines() if line.strip()}
    assert found == {'weld_automation': '(ros.ament_python)',
                     'weld_interfaces': '(ros.ament_cmake)'}, out
    # The equivalent without colcon_defaults.yaml, from anywhere:
    out = _run([_colcon(), '--log-base', str(tmp_path / 'log2'), 'list', '--names-only',
                '--base-paths', str(REPO), str(REPO / 'weld_interfaces')], cwd=tmp_path)
    assert sorted(out.split()) == ['weld_automation', 'weld_interfaces']


@pytest.mark.slow
def test_colcon_install_puts_nodes_where_ros2_run_looks(tmp_path, monkeypatch):
    build, install = tmp_path / 'build', tmp_path / 'install'
    # Only the Python package: weld_interfaces is outside these base paths
    # (installed into the venv by `make`), as an underlay package would be.
    _run([_colcon(), '--log-base', str(tmp_path / 'log'), 'build',
          '--base-paths', str(REPO), '--packages-select', 'weld_automation',
          '--build-base', str(build), '--install-base', str(install),
          '--event-handlers', 'console_direct-'], cwd=tmp_path)
    prefix = install / 'weld_automation'

    # ros2 run: package prefix from the ament index, executable in lib/<package>/.
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
    assert Path(get_package_prefix('weld_automation')) == prefix
    marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'weld_automation'
    assert marker.is_file()
    share = Path(get_package_share_directory('weld_automation'))
    assert (share / 'package.xml').read_bytes() == (REPO / 'package.xml').read_bytes()
    for cfg in (REPO / 'config').rglob('*'):
        if cfg.is_file() and not cfg.name.startswith('.'):
            assert (share / 'config' / cfg.relative_to(REPO / 'config')).is_file(), cfg

    libexec = prefix / 'lib' / 'weld_automation'
    assert sorted(p.name for p in libexec.iterdir()) == sorted(NODES)
    for name, target in NODES.items():
        exe = libexec / name
        assert os.access(exe, os.X_OK), exe
        text = exe.read_text()
        assert text.startswith('#!') and 'python' in text.splitlines()[0]
        assert f"'console_scripts','{name}'" in text or target.split(':')[0] in text
    assert not (prefix / 'bin').exists(), 'node executables must not go to bin/'

    site = next((prefix / 'lib').glob('python3*/site-packages'))
    installed = sorted(p.name for p in site.iterdir() if p.is_dir() and p.name.startswith('weld_')
                       and not p.name.endswith('-info'))
    assert installed == _source_packages()
    assert not (site / 'weld_interfaces').exists()
    assert not (site / 'test').exists()
    egg = next(site.glob('weld_automation-*.egg-info'))
    entry_points = configparser.ConfigParser()
    entry_points.read(egg / 'entry_points.txt')
    declared = {k: v.replace(' ', '') for k, v in entry_points['console_scripts'].items()}
    assert declared == NODES


def test_pip_install_gives_console_scripts_in_bin():
    try:
        dist = importlib.metadata.distribution('weld_automation')
    except importlib.metadata.PackageNotFoundError:
        pytest.skip('weld_automation is not pip-installed here (`make test` installs it)')
    scripts = {ep.name: ep.value.replace(' ', '') for ep in dist.entry_points
               if ep.group == 'console_scripts'}
    assert scripts == NODES
    bindir = Path(sys.prefix) / 'bin'
    for name in NODES:
        assert os.access(bindir / name, os.X_OK), f'{bindir / name} missing'
    assert not (Path(sys.prefix) / 'lib' / 'weld_automation').exists(), \
        'setup.cfg script_dir leaked into a pip install'
