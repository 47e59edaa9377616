"""Workpiece localisation: camera and hand-eye calibration, fiducial (QR/ArUco) pose,
joint sequencing, touch sensing and the initial torch pose.

Pure modules: :mod:`camera_calibration`, :mod:`hand_eye`, :mod:`fiducials`,
:mod:`localization`, :mod:`touch_sensing`, :mod:`torch_pose`, :mod:`synthetic`.
Nodes: :mod:`qr_localizer_node`, :mod:`touch_sensing_node`.
"""
