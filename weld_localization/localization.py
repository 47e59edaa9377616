"""Joint poses from fiducial markers: planar-square PnP, ambiguity, bHw = bHg . gHe . eHw.

The marker frame {W} is the paper's: W1=(0,0,0), W2=(0,m,0), W3=(m,m,0),
W4=(m,0,0), Z out of the plate toward the camera side. The pose comes from
``cv2.solvePnPGeneric(..., SOLVEPNP_IPPE_SQUARE)``, which returns both
solutions of a planar square. They are resolved by (1) dropping a solution
whose plate faces away from the camera (a printed marker is only seen from its
front), (2) taking the clearly better reprojection error when the ratio of the
two errors exceeds ``ambiguity_ratio``, and otherwise (3) the solution whose
normal is closer to an expected plate normal (the plates lie roughly flat in
base: +Z of base by default), or the lower error when no prior is given.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from weld_core.frames import Pose, homogeneous
from weld_core.pose_buffer import PoseBuffer as CorePoseBuffer
from weld_core.pose_buffer import PoseInterpolationError
from weld_localization.errors import (DuplicateSequenceError, MarkerPoseError, NoMarkerError,
                                      ObliqueMarkerError, PoseLookupError)
from weld_localization.fiducials import MarkerDetection


def marker_object_points(marker_size_mm: float) -> np.ndarray:
    """The paper's corner points W1..W4 of a square marker in {W}, (4, 3) mm."""
    m = float(marker_size_mm)
    return np.array([[0, 0, 0], [0, m, 0], [m, m, 0], [m, 0, 0]], dtype=float)


@dataclass(frozen=True)
class MarkerPose:
    """The pose of one marker in the camera frame.

    Attributes:
        camera_to_marker: eHw, 4x4 (mm): {W} in the optical frame {E}.
        reprojection_error_px: RMS reprojection error of the chosen solution, px.
        alternative_error_px: RMS error of the other planar solution, px (inf if none).
        ambiguous: True when the errors did not separate the two solutions and the
            prior decided.
        obliquity_deg: Angle between the view ray to the marker centre and its normal, deg.
    """

    camera_to_marker: np.ndarray
    reprojection_error_px: float
    alternative_error_px: float
    ambiguous: bool
    obliquity_deg: float


def _obliquity_deg(rotation: np.ndarray, centre_mm: np.ndarray) -> float:
    ray = centre_mm / np.linalg.norm(centre_mm)
    return float(np.degrees(np.arccos(np.clip(-rotation[:, 2] @ ray, -1.0, 1.0))))


def solve_marker_pose(corners_px: np.ndarray, marker_size_mm: float, camera_matrix: np.ndarray,
                      distortion: np.ndarray, expected_normal_camera: np.ndarray | None = None,
                      ambiguity_ratio: float = 1.5) -> MarkerPose:
    """eHw of a square marker from its corners I1..I4 (paper order).

    Args:
        corners_px: (4, 2) image corners I1..I4, px (distorted image).
        marker_size_mm: Edge length m of the marker, mm.
        camera_matrix: 3x3 K.
        distortion: plumb_bob (k1, k2, p1, p2, k3).
        expected_normal_camera: Prior for the plate normal (unit, optical frame), used
            when the reprojection errors do not separate the two solutions.
        ambiguity_ratio: Error ratio above which the better solution is taken outright.

    Returns:
        The chosen pose and its quality figures.

    Raises:
        MarkerPoseError: Degenerate corners or no solution facing the camera.
    """
    corners = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    if not np.all(np.isfinite(corners)):
        raise MarkerPoseError('marker corners are not finite')
    if abs(cv2.contourArea(corners.astype(np.float32))) < 4.0:
        raise MarkerPoseError('marker corners enclose (almost) no area')
    half = marker_size_mm / 2.0
    # IPPE_SQUARE wants (-h, h), (h, h), (h, -h), (-h, -h) about the centre; those are
    # W2, W3, W4, W1 of the paper's frame shifted by (h, h).
    canonical = np.array([[-half, half, 0], [half, half, 0], [half, -half, 0],
                          [-half, -half, 0]], dtype=np.float64)
    image_points = corners[[1, 2, 3, 0]].reshape(4, 1, 2)
    count, rvecs, tvecs, errors = cv2.solvePnPGeneric(
        canonical, image_points, np.asarray(camera_matrix, float),
        np.asarray(distortion, float).reshape(-1), flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if count == 0:
        raise MarkerPoseError('planar PnP found no pose for the marker corners')
    shift = homogeneous(np.eye(3), [-half, -half, 0.0])
    candidates = []
    for rvec, tvec, error in zip(rvecs, tvecs, np.asarray(errors).reshape(-1)):
        rotation, _ = cv2.Rodrigues(rvec)
        centre = np.asarray(tvec, float).reshape(3)
        if centre[2] <= 0.0 or rotation[:, 2] @ centre >= 0.0:
            continue  # behind the camera, or its face turned away from it
        candidates.append((float(error), homogeneous(rotation, centre) @ shift, rotation, centre))
    if not candidates:
        raise MarkerPoseError('no planar PnP solution shows the marker face to the camera')
    candidates.sort(key=lambda c: c[0])
    best = candidates[0]
    alternative = candidates[1][0] if len(candidates) > 1 else math.inf
    ambiguous = False
    if len(candidates) > 1 and alternative < ambiguity_ratio * max(best[0], 1e-9):
        ambiguous = True
        if expected_normal_camera is not None:
            prior = np.asarray(expected_normal_camera, float)
            prior = prior / np.linalg.norm(prior)
            best = max(candidates[:2], key=lambda c: float(c[2][:, 2] @ prior))
            alternative = [c[0] for c in candidates[:2] if c is not best][0]
    return MarkerPose(camera_to_marker=best[1], reprojection_error_px=best[0],
                      alternative_error_px=alternative, ambiguous=ambiguous,
                      obliquity_deg=_obliquity_deg(best[2], best[3]))


@dataclass(frozen=True)
class JointEstimate:
    """One joint located by its marker.

    Attributes:
        sequence_number: Place in the welding sequence.
        name: Joint name from the payload ('' if none).
        marker_type: ``'qr'``, ``'aruco'`` or ``'apriltag'``.
        marker_size_mm: Marker edge, mm.
        joint_in_base: bHw (mm).
        joint_in_camera: eHw (mm).
        corners_px: (4, 2) corners I1..I4, px.
        reprojection_error_px: RMS reprojection error, px.
        obliquity_deg: View obliquity, deg.
        ambiguous: The planar ambiguity was decided by the prior.
    """

    sequence_number: int
    name: str
    marker_type: str
    marker_size_mm: float
    joint_in_base: Pose
    joint_in_camera: Pose
    corners_px: np.ndarray
    reprojection_error_px: float
    obliquity_deg: float
    ambiguous: bool


@dataclass(frozen=True)
class LocalizationSettings:
    """How markers become joints.

    Attributes:
        marker_size_mm: Edge of the markers, mm (the paper's QR: 60.1 mm).
        max_obliquity_deg: Largest allowed angle between view ray and marker normal, deg.
        max_reprojection_error_px: Largest allowed RMS reprojection error, px.
        ambiguity_ratio: See :func:`solve_marker_pose`.
        expected_normal_base: Prior plate normal in base (unit); None for no prior.
    """

    marker_size_mm: float = 60.1
    max_obliquity_deg: float = 60.0
    max_reprojection_error_px: float = 3.0
    ambiguity_ratio: float = 1.5
    expected_normal_base: tuple[float, float, float] | None = (0.0, 0.0, 1.0)


def localize_markers(markers: Iterable[MarkerDetection], camera_matrix: np.ndarray,
                     distortion: np.ndarray, tcp_in_base: Pose, camera_in_tcp: Pose,
                     settings: LocalizationSettings = LocalizationSettings(),
                     ) -> list[JointEstimate]:
    """Joint poses in base from the markers of one image: bHw = bHg . gHe . eHw.

    Args:
        markers: Decoded markers of the image.
        camera_matrix: 3x3 K.
        distortion: plumb_bob coefficients.
        tcp_in_base: bHg, the TCP pose at the image's stamp (mm).
        camera_in_tcp: gHe, the hand-eye transform (mm).
        settings: Marker size, limits and prior.

    Returns:
        The joints ordered by sequence number.

    Raises:
        NoMarkerError: No marker given.
        DuplicateSequenceError: Two markers with the same sequence number.
        ObliqueMarkerError: A marker seen more obliquely than allowed.
        MarkerPoseError: A marker pose cannot be solved or reprojects badly.
    """
    markers = list(markers)
    if not markers:
        raise NoMarkerError('no joint marker in view')
    seen: dict[int, MarkerDetection] = {}
    for marker in markers:
        if marker.sequence_number in seen:
            other = seen[marker.sequence_number]
            raise DuplicateSequenceError(
                f'two markers carry sequence number {marker.sequence_number} '
                f'({other.payload!r} at {np.round(other.corners_px.mean(axis=0)).tolist()} px '
                f'and {marker.payload!r} at {np.round(marker.corners_px.mean(axis=0)).tolist()} px)')
        seen[marker.sequence_number] = marker
    base_to_camera = tcp_in_base.to_matrix() @ camera_in_tcp.to_matrix()
    prior = None
    if settings.expected_normal_base is not None:
        prior = base_to_camera[:3, :3].T @ np.asarray(settings.expected_normal_base, float)
    joints = []
    for marker in sorted(markers, key=lambda m: m.sequence_number):
        pose = solve_marker_pose(marker.corners_px, settings.marker_size_mm, camera_matrix,
                                 distortion, prior, settings.ambiguity_ratio)
        label = f'{marker.marker_type} marker seq={marker.sequence_number}'
        if pose.obliquity_deg > settings.max_obliquity_deg:
            raise ObliqueMarkerError(
                f'{label} is seen at {pose.obliquity_deg:.1f} deg from its normal (limit '
                f'{settings.max_obliquity_deg:g} deg): move the camera over the marker')
        if pose.reprojection_error_px > settings.max_reprojection_error_px:
            raise MarkerPoseError(
                f'{label} reprojects with {pose.reprojection_error_px:.2f} px RMS (limit '
                f'{settings.max_reprojection_error_px:g} px): wrong marker size or intrinsics?')
        joints.append(JointEstimate(
            sequence_number=marker.sequence_number, name=marker.name,
            marker_type=marker.marker_type, marker_size_mm=settings.marker_size_mm,
            joint_in_base=Pose.from_matrix(base_to_camera @ pose.camera_to_marker),
            joint_in_camera=Pose.from_matrix(pose.camera_to_marker),
            corners_px=np.asarray(marker.corners_px, float),
            reprojection_error_px=pose.reprojection_error_px,
            obliquity_deg=pose.obliquity_deg, ambiguous=pose.ambiguous))
    return joints


def draw_joints(gray: np.ndarray, joints: Iterable[JointEstimate], camera_matrix: np.ndarray,
                distortion: np.ndarray) -> np.ndarray:
    """The debug image: each marker's outline, its {W} axes and its sequence number and name.

    Args:
        gray: The 8-bit grey image the joints were found in.
        joints: The joints found.
        camera_matrix: 3x3 K.
        distortion: plumb_bob coefficients.

    Returns:
        BGR image (X of {W} red, Y green, Z blue, half a marker edge long).
    """
    drawn = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    for joint in joints:
        corners = np.round(joint.corners_px).reshape(-1, 1, 2).astype(np.int32)
        cv2.polylines(drawn, [corners], True, (0, 255, 0), 2)
        pose = joint.joint_in_camera.to_matrix()
        cv2.drawFrameAxes(drawn, camera_matrix, distortion, cv2.Rodrigues(pose[:3, :3])[0],
                          pose[:3, 3], joint.marker_size_mm * 0.5, 3)
        u, v = joint.corners_px[0]
        cv2.putText(drawn, f'{joint.sequence_number} {joint.name}', (int(u), int(v) - 10),
                    cv2.FONT_HERSHEY_SIMPLEX, 1.0, (0, 0, 255), 2)
    return drawn


class PoseBuffer(CorePoseBuffer):
    """Recent stamped TCP poses; the pose at an image's stamp by interpolation.

    Args:
        capacity: Poses kept (oldest dropped first).
    """

    def __init__(self, capacity: int = 500) -> None:
        super().__init__(capacity=capacity)

    def pose_at(self, stamp_s: float, tolerance_s: float = 0.05) -> Pose:
        """The pose at an image's stamp: interpolated (linear, slerp) between neighbours.

        A stamp outside the buffered span is allowed by ``tolerance_s`` (the robot
        is then taken as standing at the nearest pose).

        Raises:
            PoseLookupError: Empty buffer, or the stamp is outside the span by more
                than the tolerance.
        """
        try:
            return self.at(stamp_s, tolerance_s)
        except PoseInterpolationError as exc:
            raise PoseLookupError(f'image: {exc}') from None
