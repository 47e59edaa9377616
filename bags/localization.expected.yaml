# Expected outputs of a replay of the bag beside this file (weld_bringup/regress.py).
# Regenerate: weld regress record --only NAME; accept a change: weld regress update.
name: localization
kind: localization
description: qr_localizer Localize from one frame of the sim camera at the job's capture pose over config/scenes/short_joint.yaml,
  2x2 binning (1224 x 1024 px)
bag: localization
inputs:
  parameters: {}
  localize_timeout_s: 0.5
  capture_pose_kuka: [361.0, 149.0, 10.0, 0.0, 89.0, 0.0]
  camera_binning: 2
tolerances: {joints.*.position_mm.*: 0.05, joints.*.kuka_abc_deg.*: 0.05, joints.*.reprojection_error_px: 0.02}
expected:
  success: true
  message: '1 joint(s): sequence [1] (from the latest image, none arrived after the request)'
  joints:
  - sequence: 1
    name: short_1
    marker_type: qr
    position_mm: [356.1254, 86.9833, -19.956]
    kuka_abc_deg: [3.5286, 4.8126, -0.7969]
    reprojection_error_px: 0.3039
recorded:
  live_result:
    joints:
    - sequence: 1
      name: short_1
      marker_type: qr
      position_mm: [356.1254, 86.9833, -19.956]
      kuka_abc_deg: [3.5286, 4.8126, -0.7969]
      reprojection_error_px: 0.3039
  truth:
    joints:
    - sequence: 1
      position_mm: [357.9686, 88.4153, -22.1702]
      kuka_abc_deg: [3.6545, 1.5282, -0.9563]
  date: 2026-12-13 17:53 UTC
  commit: 2c01554
  command: weld regress record --only localization
