"""The initial torch pose relative to the joint frame {W} (paper section 2.1.2).

The torch takes KUKA angles A=90, B=80, C=0 deg relative to {W}: the wire (TCP X
axis) lies in the Y-Z plane of {W}, so the work angle is 90 deg whatever the
plate's orientation in base, and it leans 10 deg toward +Y (the weld direction),
a forehand travel angle. C=0 keeps the profiler's laser line across the seam.

The sequencer calls :func:`initial_torch_pose` (or :func:`approach_poses` for the
clearance move first) with the joint pose from localisation; the parameters come
from :class:`TorchPoseParameters`, which reads a plain dict (YAML or ROS
parameters).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from weld_core.config import dataclass_from_dict
from weld_core.errors import ConfigError
from weld_core.frames import Pose, homogeneous, kuka_abc_to_matrix


@dataclass(frozen=True)
class TorchPoseParameters:
    """Torch orientation and position relative to {W}.

    Attributes:
        a_deg: KUKA A of the TCP relative to {W}, deg (rotation about Z).
        b_deg: KUKA B, deg (90 - travel angle).
        c_deg: KUKA C, deg (rotation about the wire).
        standoff_mm: Height of the TCP (wire tip) above the {W} origin along Z of {W}, mm.
        offset_x_mm: Offset of the TCP along X of {W}, mm.
        offset_y_mm: Offset of the TCP along Y of {W} (the weld axis), mm.
        clearance_mm: Extra height of the approach pose above the start pose, mm.
    """

    a_deg: float = 90.0
    b_deg: float = 80.0
    c_deg: float = 0.0
    standoff_mm: float = 15.0
    offset_x_mm: float = 0.0
    offset_y_mm: float = 0.0
    clearance_mm: float = 50.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ConfigError(f'{f.name}={value!r} must be finite')
        if not -90.0 < self.b_deg < 90.0:
            raise ConfigError(f'b_deg={self.b_deg!r} must be in (-90, 90) (gimbal lock at 90)')
        if self.standoff_mm < 0.0:
            raise ConfigError(f'standoff_mm={self.standoff_mm!r} must be >= 0')
        if self.clearance_mm < 0.0:
            raise ConfigError(f'clearance_mm={self.clearance_mm!r} must be >= 0')

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TorchPoseParameters:
        """Build from a dict of the field names (unknown keys are an error).

        Raises:
            ConfigError: An unknown key or an invalid value.
        """
        return dataclass_from_dict(cls, values, 'torch pose')

    @property
    def travel_angle_deg(self) -> float:
        """Travel angle (lean of the wire from the plate normal in the weld direction), deg."""
        return 90.0 - self.b_deg

    def tcp_in_joint(self, extra_height_mm: float = 0.0) -> np.ndarray:
        """The TCP pose in {W}, wHg, as a 4x4 transform (mm).

        Args:
            extra_height_mm: Height added along Z of {W}, mm.
        """
        return homogeneous(kuka_abc_to_matrix(self.a_deg, self.b_deg, self.c_deg),
                           [self.offset_x_mm, self.offset_y_mm,
                            self.standoff_mm + extra_height_mm])


def initial_torch_pose(joint_in_base: Pose,
                       parameters: TorchPoseParameters = TorchPoseParameters()) -> Pose:
    """TCP pose in base for the start of touch sensing: bHg = bHw . wHg.

    Args:
        joint_in_base: bHw, the joint frame {W} in base (mm).
        parameters: Torch orientation and stand-off relative to {W}.

    Returns:
        The TCP pose in base (mm).
    """
    return Pose.from_matrix(joint_in_base.to_matrix() @ parameters.tcp_in_joint())


def approach_poses(joint_in_base: Pose,
                   parameters: TorchPoseParameters = TorchPoseParameters()) -> list[Pose]:
    """The clearance pose straight above the start pose, then the start pose, in base.

    Both have the torch orientation, so the final approach is a straight move
    along -Z of {W} without reorienting near the plate.

    Args:
        joint_in_base: bHw (mm).
        parameters: Torch pose parameters.

    Returns:
        ``[clearance pose, start pose]`` in base (mm).
    """
    w = joint_in_base.to_matrix()
    return [Pose.from_matrix(w @ parameters.tcp_in_joint(parameters.clearance_mm)),
            Pose.from_matrix(w @ parameters.tcp_in_joint())]


def joint_from_torch_pose(tcp_in_base: Pose,
                          parameters: TorchPoseParameters = TorchPoseParameters()) -> Pose:
    """Recover bHw from a torch pose made by :func:`initial_torch_pose` (its inverse).

    Args:
        tcp_in_base: bHg (mm).
        parameters: The parameters the pose was made with.

    Returns:
        bHw (mm).
    """
    return Pose.from_matrix(tcp_in_base.to_matrix() @ np.linalg.inv(parameters.tcp_in_joint()))
