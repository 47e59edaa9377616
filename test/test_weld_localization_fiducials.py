"""QR/ArUco detection, corner convention, refinement, marker pose and the error paths,
on synthetic pinhole images with known truth."""

import cv2
import numpy as np
import pytest

from weld_core.frames import Pose, homogeneous, rotation_x
from weld_localization.errors import (DuplicateSequenceError, ImageReadError, NoMarkerError,
                                      ObliqueMarkerError, PayloadError, PoseLookupError)
from weld_localization.fiducials import (detect_aruco_markers, detect_qr_codes, load_image,
                                         make_payload, parse_payload)
from weld_localization.localization import (LocalizationSettings, PoseBuffer, localize_markers,
                                            marker_object_points, solve_marker_pose)
from weld_localization.synthetic import (PinholeRenderer, aruco_texture, look_at_marker,
                                         qr_texture)

K = np.array([[1400.0, 0.0, 640.0], [0.0, 1400.0, 512.0], [0.0, 0.0, 1.0]])
D = np.array([-0.08, 0.1, 0.0005, -0.0003, -0.01])
SIZE = (1280, 1024)
M = 60.1


@pytest.fixture(scope='module')
def renderer():
    return PinholeRenderer(K, D, SIZE)


def test_payload_format():
    assert parse_payload(make_payload(3, 'plate_A')) == (3, 'plate_A')
    assert parse_payload('7') == (7, '')
    for bad in ('hello', 'weldjoint:', 'weldjoint:x', ''):
        with pytest.raises(PayloadError):
            parse_payload(bad)


@pytest.mark.parametrize('spin_deg', [0.0, 33.0, 90.0, 160.0, 200.0, 270.0, 315.0])
def test_qr_corners_follow_the_paper_convention(renderer, spin_deg):
    pose = look_at_marker(300.0, 6.0, -8.0, spin_deg, (10.0, -5.0), M)
    image = renderer.render([(qr_texture(2, 'J2', M), pose)], seed=int(spin_deg))
    truth = renderer.project(marker_object_points(M), pose)
    result = detect_qr_codes(image)
    assert len(result.markers) == 1, result.rejected
    marker = result.markers[0]
    assert (marker.sequence_number, marker.name) == (2, 'J2')
    assert marker.refined
    # corner k is W(k+1): a wrong cyclic order would be off by a whole side (~280 px)
    raw_error = np.linalg.norm(marker.raw_corners_px - truth, axis=1)
    refined_error = np.linalg.norm(marker.corners_px - truth, axis=1)
    assert raw_error.max() < 10.0
    assert refined_error.max() < 0.6
    assert refined_error.mean() <= raw_error.mean()


def test_qr_pose_matches_truth(renderer):
    pose = look_at_marker(350.0, -7.0, 9.0, 20.0, (-20.0, 15.0), M)
    image = renderer.render([(qr_texture(1, '', M), pose)])
    marker = detect_qr_codes(image).markers[0]
    solved = solve_marker_pose(marker.corners_px, M, K, D)
    truth = Pose.from_matrix(pose)
    got = Pose.from_matrix(solved.camera_to_marker)
    assert got.translation_error_mm(truth) < 1.0
    assert got.rotation_error_deg(truth) < 1.0
    assert solved.reprojection_error_px < 0.5
    # Z of {W} points back toward the camera
    assert solved.camera_to_marker[:3, 2] @ solved.camera_to_marker[:3, 3] < 0


def test_three_joints_in_sequence_with_the_hand_eye_chain(renderer):
    tcp_in_base = Pose.from_kuka(400.0, 50.0, 420.0, 0.0, 90.0, 0.0)
    camera_in_tcp = Pose.from_kuka(-30.0, 20.0, 60.0, 90.0, 0.0, 180.0)
    base_to_camera = tcp_in_base.to_matrix() @ camera_in_tcp.to_matrix()
    placements, truths = [], {}
    for seq, offset in ((3, (-85.0, -30.0)), (1, (0.0, 30.0)), (2, (85.0, -35.0))):
        eHw = look_at_marker(330.0 + 10 * seq, 4.0 * seq - 6, -3.0, 15.0 * seq, offset, M)
        placements.append((qr_texture(seq, f'J{seq}', M), eHw))
        truths[seq] = Pose.from_matrix(base_to_camera @ eHw)
    image = renderer.render(placements)
    result = detect_qr_codes(image)
    joints = localize_markers(result.markers, K, D, tcp_in_base, camera_in_tcp,
                              LocalizationSettings(marker_size_mm=M, expected_normal_base=None))
    assert [j.sequence_number for j in joints] == [1, 2, 3]
    assert [j.name for j in joints] == ['J1', 'J2', 'J3']
    for joint in joints:
        assert joint.joint_in_base.translation_error_mm(truths[joint.sequence_number]) < 1.5
        assert joint.joint_in_base.rotation_error_deg(truths[joint.sequence_number]) < 1.0


def test_aruco_and_apriltag(renderer):
    pose = look_at_marker(320.0, 5.0, 5.0, 140.0, (0.0, 0.0), M)
    for dictionary in ('DICT_4X4_50', 'DICT_APRILTAG_36h11'):
        image = renderer.render([(aruco_texture(7, M, dictionary), pose)])
        result = detect_aruco_markers(image, dictionary, id_to_sequence={7: 2})
        assert len(result.markers) == 1
        marker = result.markers[0]
        assert marker.sequence_number == 2
        truth = renderer.project(marker_object_points(M), pose)
        assert np.linalg.norm(marker.corners_px - truth, axis=1).max() < 0.5
    rejected = detect_aruco_markers(image, 'DICT_APRILTAG_36h11', id_to_sequence={1: 1})
    assert not rejected.markers and 'id 7' in rejected.rejected[0]
    with pytest.raises(ValueError, match='unknown ArUco dictionary'):
        detect_aruco_markers(image, 'DICT_NOPE')


def test_foreign_qr_payload_is_rejected_with_a_reason(renderer):
    pose = look_at_marker(300.0)
    image = renderer.render([(qr_texture(1, payload='https://example.com', marker_size_mm=M),
                              pose)])
    result = detect_qr_codes(image)
    assert not result.markers
    assert 'not a joint payload' in result.rejected[0]


def test_no_marker_in_view(renderer):
    empty = renderer.render([])
    assert detect_qr_codes(empty).markers == []
    with pytest.raises(NoMarkerError):
        localize_markers([], K, D, Pose(), Pose())


def test_duplicate_sequence_numbers(renderer):
    placements = [(qr_texture(4, 'a', M), look_at_marker(320.0, offset_mm=(-90.0, 0.0))),
                  (qr_texture(4, 'b', M), look_at_marker(320.0, offset_mm=(90.0, 0.0)))]
    result = detect_qr_codes(renderer.render(placements))
    assert len(result.markers) == 2
    with pytest.raises(DuplicateSequenceError, match='sequence number 4'):
        localize_markers(result.markers, K, D, Pose(), Pose(),
                         LocalizationSettings(expected_normal_base=None))


def test_too_oblique_marker(renderer):
    pose = look_at_marker(300.0, tilt_x_deg=50.0, marker_size_mm=M)
    result = detect_qr_codes(renderer.render([(qr_texture(1, '', M), pose)]))
    assert result.markers
    with pytest.raises(ObliqueMarkerError, match='from its normal'):
        localize_markers(result.markers, K, D, Pose(), Pose(),
                         LocalizationSettings(max_obliquity_deg=35.0, expected_normal_base=None))
    joints = localize_markers(result.markers, K, D, Pose(), Pose(),
                              LocalizationSettings(max_obliquity_deg=70.0,
                                                   expected_normal_base=None))
    assert joints[0].obliquity_deg == pytest.approx(50.0, abs=3.0)


def test_planar_ambiguity_resolved_by_the_prior():
    # a small, nearly fronto-parallel marker far away: both IPPE solutions fit about equally
    pose = homogeneous(rotation_x(180.0) @ rotation_x(12.0), [0.0, 0.0, 900.0])
    corners = cv2.projectPoints(marker_object_points(20.0), cv2.Rodrigues(pose[:3, :3])[0],
                                pose[:3, 3], K, np.zeros(5))[0].reshape(4, 2)
    rng = np.random.default_rng(3)
    corners += rng.normal(0.0, 0.3, corners.shape)
    true_normal = pose[:3, 2]
    mirrored = true_normal * np.array([1.0, -1.0, 1.0])   # the flipped candidate's side
    with_prior = solve_marker_pose(corners, 20.0, K, np.zeros(5), true_normal, 10.0)
    assert with_prior.ambiguous
    assert np.degrees(np.arccos(with_prior.camera_to_marker[:3, 2] @ true_normal)) < 8.0
    against = solve_marker_pose(corners, 20.0, K, np.zeros(5), mirrored, 10.0)
    assert against.camera_to_marker[:3, 2] @ mirrored > with_prior.camera_to_marker[:3, 2] @ mirrored


def test_unreadable_or_missing_image(tmp_path):
    with pytest.raises(ImageReadError, match='does not exist'):
        load_image(str(tmp_path / 'missing.png'))
    junk = tmp_path / 'junk.png'
    junk.write_bytes(b'not a png')
    with pytest.raises(ImageReadError, match='not a readable image'):
        load_image(str(junk))
    with pytest.raises(ImageReadError):
        detect_qr_codes(np.zeros((10, 10), np.float32))


def test_pose_buffer_interpolates_and_refuses_gaps():
    buffer = PoseBuffer()
    with pytest.raises(PoseLookupError, match='no robot pose'):
        buffer.pose_at(1.0)
    buffer.add(1.0, Pose.from_kuka(0, 0, 0, 0, 0, 0))
    buffer.add(2.0, Pose.from_kuka(10, 0, 0, 20, 0, 0))
    mid = buffer.pose_at(1.5)
    np.testing.assert_allclose(mid.position_mm, [5, 0, 0], atol=1e-9)
    assert mid.to_kuka()[3] == pytest.approx(10.0)
    with pytest.raises(PoseLookupError, match='outside'):
        buffer.pose_at(3.0, tolerance_s=0.1)
    assert buffer.pose_at(2.05, tolerance_s=0.1).position_mm[0] == pytest.approx(10.0)
