# Expected outputs of a replay of the bag beside this file (weld_bringup/regress.py).
# Regenerate: weld regress record --only NAME; accept a change: weld regress update.
name: seam_scan
kind: seam_scan
description: 'laser_profiler ScanSeam over config/scenes/short_joint.yaml joint 1: true seam, 15 mm overscan,
  20 mm/s both ways, profiles at 20 Hz; replayed through laser_profiler with a replayed robot'
bag: seam_scan
inputs:
  goal:
    joint_sequence: 1
    seam_frame_kuka: [352.5303, 45.0117, -29.7383, 2.0, 1.5, -1.0]
    scan_length_mm: 150.0
    speed_mm_s: 20.0
    profile_spacing_mm: 1.0
    single_pass: false
  parameters: {}
tolerances: {features.*_mm.value: 0.05, features.*_deg.value: 0.2, features.*.spread: 0.05, features.groove_angle_deg.spread: 0.2,
  features.*.samples: 15, features.length_mm: 0.5, features.start_point_mm.*: 0.5, features.end_point_mm.*: 0.5,
  features.top_tilt_deg: 0.1, features.confidence: 0.05, profiles: 15, stalls: 1000000000.0}
expected:
  success: true
  message: 150 profiles on the specimen, length 119.5 mm (start found, end found)
  profiles: 187
  moves: 3
  stalls: 0
  features:
    thickness_mm: {value: 8.4993, spread: 0.0046, samples: 148}
    groove_angle_deg: {value: 70.0008, spread: 0.064, samples: 150}
    root_gap_mm: {value: 1.474, spread: 0.0, samples: 147}
    root_face_mm: {value: 1.4812, spread: 0.0056, samples: 145}
    length_mm: 119.5031
    start_point_mm: [352.3251, 60.2493, -30.2723]
    end_point_mm: [348.1007, 179.6595, -32.3572]
    top_tilt_deg: -0.0871
    confidence: 1.0
recorded:
  live_result:
    message: 150 profiles on the specimen, length 119.5 mm (start found, end found)
    features:
      thickness_mm: {value: 8.4993, spread: 0.0046, samples: 148}
      groove_angle_deg: {value: 70.0008, spread: 0.064, samples: 150}
      root_gap_mm: {value: 1.474, spread: 0.0, samples: 147}
      root_face_mm: {value: 1.4812, spread: 0.0056, samples: 145}
      length_mm: 119.5031
      start_point_mm: [352.3251, 60.2493, -30.2723]
      end_point_mm: [348.1007, 179.6595, -32.3572]
      top_tilt_deg: -0.0871
      confidence: 1.0
  truth: {thickness_mm: 8.5, groove_angle_deg: 70.0, root_gap_mm: 1.5, root_face_mm: 1.5, length_mm: 120.0}
  date: 2026-12-13 17:52 UTC
  commit: 2c01554
  command: weld regress record --only seam_scan
