"""Parameters shared by the sim nodes; :mod:`weld_core.parameters` declares them.

Every sim node takes the same ``scene_file`` (path to a scene YAML) and
``seed`` (int, -1: the scene file's seed), so one parameter file serves all of
them; ``cell_truth_dir`` points at the TRUE calibration the simulator renders
with (default config/cell/sim_truth).
"""

from __future__ import annotations

from weld_core.parameters import Param, declare, violation
from weld_sim.calibration import config_dir

__all__ = ['Param', 'common_params', 'declare', 'violation']


def common_params() -> list[Param]:
    """scene_file, seed, cell_truth_dir: the same in every sim node."""
    return [
        Param('scene_file', str(config_dir() / 'scenes' / 'paper_three_joints.yaml'),
              'Scene YAML (true joints, grooves, QR codes); the same file for all sim nodes',
              read_only=True),
        Param('seed', -1, 'Seed of the scene and the sensor noise; -1 uses the scene file seed',
              -1, 2 ** 31 - 1, read_only=True),
        Param('cell_truth_dir', str(config_dir() / 'cell' / 'sim_truth'),
              'Folder of the TRUE cell calibration the simulator uses', read_only=True),
    ]
