"""The weld_automation ament_python package (see docs/SETUP.md).

colcon on a full ROS 2 install puts every node under
``lib/weld_automation/`` (setup.cfg), where ``ros2 run weld_automation NODE``
looks; ``pip install`` (editable or not) puts the same console scripts in the
environment's ``bin/``.
"""
import os

from setuptools import find_packages, setup

package_name = 'weld_automation'
here = os.path.dirname(os.path.abspath(__file__))

# Node executables: ``ros2 run weld_automation <name>`` / ``.venv/bin/<name>``.
console_scripts = [
    'weld = weld_bringup.cli:main',
    'sim_cell = weld_sim.sim_cell_node:main',
    'rsi_bridge = weld_rsi_bridge.rsi_bridge_node:main',
    'welder_io = weld_rsi_bridge.welder_io_node:main',
    'qr_localizer = weld_localization.qr_localizer_node:main',
    'touch_sensing = weld_localization.touch_sensing_node:main',
    'angle_compensation = weld_localization.angle_compensation_node:main',
    'laser_profiler = weld_laser.laser_profiler_node:main',
    'multipass_planner = weld_scheduler.multipass_planner_node:main',
    'sequencer = weld_bringup.sequencer_node:main',
    'talker = weld_bringup.talker_node:main',
]


def tree_data_files(directory, prefix):
    """(install dir, [files]) pairs for every file under ``directory``."""
    pairs = []
    root = os.path.join(here, directory)
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(('.', '__')))
        files = sorted(
            os.path.relpath(os.path.join(dirpath, f), here)
            for f in filenames
            if not f.startswith('.') and not f.endswith(('.pyc', '~'))
        )
        if files:
            rel = os.path.relpath(dirpath, root)
            target = prefix if rel == '.' else os.path.join(prefix, rel)
            pairs.append((target, files))
    return pairs


data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    ('share/' + package_name, ['package.xml']),
]
data_files += tree_data_files('config', os.path.join('share', package_name, 'config'))
data_files.append(('share/' + package_name + '/launch', ['weld_bringup/launch/sim.launch.py']))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(
        where=here,
        include=['weld_*'],
        exclude=['weld_interfaces', 'weld_interfaces.*'],
    ),
    data_files=data_files,
    # Runtime dependencies come from ROS (package.xml) or, in the pip-only
    # environment, from requirements.txt: install_requires stays minimal so
    # that colcon builds on a full ROS install never reach for PyPI.
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='weld_automation maintainers',
    maintainer_email='weld-automation@example.com',
    description='Sensor-driven multi-pass robotic arc welding (ROS 2 Jazzy)',
    license='Apache-2.0',
    python_requires='>=3.10',
    tests_require=['pytest'],
    entry_points={'console_scripts': console_scripts},
)
