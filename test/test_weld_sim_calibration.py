"""Cell calibration: truth vs nominal errors, files in ROS camera_info format, bad files."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from weld_sim.calibration import (CalibrationErrors, CellCalibration, load_cell,
                                  nominal_from_truth, truth_with_tcp_error, write_cell)
from weld_sim.errors import CalibrationFileError

REPO = Path(__file__).resolve().parents[1]


def test_nominal_differs_from_truth_by_the_configured_error_sizes():
    truth = CellCalibration()
    errors = CalibrationErrors()
    for seed in range(10):
        nominal = nominal_from_truth(truth, seed, errors)
        assert nominal.hand_eye.translation_error_mm(truth.hand_eye) == \
            pytest.approx(errors.hand_eye_translation_mm)
        assert nominal.hand_eye.rotation_error_deg(truth.hand_eye) == \
            pytest.approx(math.degrees(0.0049), rel=1e-6)
        assert nominal.hand_laser.translation_error_mm(truth.hand_laser) == pytest.approx(0.3)
        assert abs(nominal.camera.fx - truth.camera.fx) < 5 * errors.focal_px
    assert nominal_from_truth(truth, 1).hand_eye.position_mm.tolist() == \
        nominal_from_truth(truth, 1).hand_eye.position_mm.tolist()
    tcp = truth_with_tcp_error(truth, 3)
    assert np.linalg.norm(tcp.wire_tip_offset_mm) == pytest.approx(1.03)


def test_the_true_mount_looks_down_at_the_marker_from_about_350_mm():
    from weld_core.frames import Pose
    truth = CellCalibration()
    tcp = Pose.from_kuka(0, 0, 0, 90.0, 80.0, 0.0)         # initial pose in {W}
    camera = tcp @ truth.hand_eye
    centre_w = np.array([30.05, 30.05, 0.0])                # middle of the 60.1 mm code
    in_cam = camera.inverse().transform_points(centre_w[None])[0]
    assert 320.0 < in_cam[2] < 380.0
    assert np.hypot(in_cam[0], in_cam[1]) < 20.0            # near the image centre
    laser = tcp @ truth.hand_laser
    assert laser.rotation[:, 2] @ np.array([0.0, 0.0, -1.0]) > 0.95   # looks down
    assert 190.0 < laser.position_mm[2] < 455.0                       # within its range


def test_files_round_trip_and_the_shipped_files_load(tmp_path):
    truth = truth_with_tcp_error(CellCalibration(), 5)
    write_cell(truth, tmp_path, 'test', truth=True)
    back = load_cell(tmp_path)
    assert back.hand_eye.translation_error_mm(truth.hand_eye) < 1e-5
    assert back.camera == truth.camera
    np.testing.assert_allclose(back.wire_tip_offset_mm, truth.wire_tip_offset_mm, atol=1e-6)
    info = yaml.safe_load((tmp_path / 'camera_info.yaml').read_text())
    assert info['distortion_model'] == 'plumb_bob' and info['camera_matrix']['rows'] == 3
    nominal, true = load_cell(REPO / 'config' / 'cell'), load_cell(REPO / 'config' / 'cell' /
                                                                 'sim_truth')
    assert nominal.hand_eye.translation_error_mm(true.hand_eye) == pytest.approx(1.4181, abs=1e-3)
    assert nominal.wire_tip_offset_mm == (0.0, 0.0, 0.0)


def test_bad_calibration_files_name_the_problem(tmp_path):
    write_cell(CellCalibration(), tmp_path, 'test')
    (tmp_path / 'hand_eye.yaml').write_text('parent: tcp\ntranslation_mm: [1, 2]\n')
    with pytest.raises(CalibrationFileError, match='hand_eye.yaml'):
        load_cell(tmp_path)
    (tmp_path / 'hand_eye.yaml').write_text('translation_mm: [1, 2, 3\n')
    with pytest.raises(CalibrationFileError, match='not valid YAML'):
        load_cell(tmp_path)
    (tmp_path / 'camera_info.yaml').unlink()
    with pytest.raises(CalibrationFileError, match='cannot read'):
        load_cell(tmp_path)
