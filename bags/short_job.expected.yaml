# Expected outputs of a replay of the bag beside this file (weld_bringup/regress.py).
# Regenerate: weld regress record --only NAME; accept a change: weld regress update.
name: short_job
kind: job
description: 'the whole short-joint job (config/scenes/short_joint.yaml) as test_weld_bringup_job_e2e.py
  runs it; replayed: the groove the job measured into multipass_planner on the job''s /clock'
bag: short_job
inputs:
  parameters: {}
  procedure_file: config/wps/paper_table_3_8.yaml
  joints: [1]
tolerances: {joints.*.schedule.passes.*_mm_s: 0.01, joints.*.schedule.passes.*_mm: 0.01, joints.*.schedule.passes.*_deg: 0.01,
  joints.*.schedule.passes.*_mm2: 0.01, joints.*.schedule.passes.*_g: 0.01, joints.*.schedule.passes.*_s: 0.01,
  joints.*.schedule.passes.current_a: 0.1, joints.*.schedule.passes.voltage_v: 0.01, joints.*.schedule.total_*: 0.05}
expected:
  joints:
  - sequence: 1
    success: true
    message: 4 passes in 3 layers, C=1.0000, 64.7 g, 128 s arc, procedure paper_table_3_8 (Loukas et al.
      2022, Table 3.8 and section 3.3; assumptions marked per key)
    features:
      thickness_mm: {value: 8.4997, spread: 0.005, samples: 211}
      groove_angle_deg: {value: 69.9981, spread: 0.0631, samples: 211}
      root_gap_mm: {value: 1.4991, spread: 0.0222, samples: 210}
      root_face_mm: {value: 1.4992, spread: 0.0166, samples: 210}
      length_mm: 120.1052
      start_point_mm: [352.3336, 60.0217, -30.268]
      end_point_mm: [348.0605, 180.0326, -32.3641]
      top_tilt_deg: -0.0171
      confidence: 0.9618
    schedule:
      procedure: paper_table_3_8
      passes:
      - {index: 1, layer: 1, pass_in_layer: 1, wire_feed_speed_mm_s: 41.66, travel_speed_mm_s: 2.0, current_a: 90.0,
        voltage_v: 19.4, lateral_offset_mm: 0.0, height_mm: 0.0, work_angle_deg: 0.0, weave_width_mm: 0.0,
        bead_area_mm2: 24.2649, consumable_mass_g: 22.2113, arc_time_s: 60.0526, rescan_after: true}
      - {index: 2, layer: 2, pass_in_layer: 1, wire_feed_speed_mm_s: 75.0, travel_speed_mm_s: 5.0, current_a: 141.5,
        voltage_v: 21.8, lateral_offset_mm: 0.0, height_mm: 4.6384, work_angle_deg: 0.0, weave_width_mm: 2.0,
        bead_area_mm2: 17.4735, consumable_mass_g: 15.9947, arc_time_s: 24.021, rescan_after: true}
      - {index: 3, layer: 3, pass_in_layer: 1, wire_feed_speed_mm_s: 68.3, travel_speed_mm_s: 5.5, current_a: 131.0,
        voltage_v: 21.3, lateral_offset_mm: -2.1171, height_mm: 6.5154, work_angle_deg: -10.0, weave_width_mm: 2.0,
        bead_area_mm2: 14.466, consumable_mass_g: 13.2416, arc_time_s: 21.8373, rescan_after: false}
      - {index: 4, layer: 3, pass_in_layer: 2, wire_feed_speed_mm_s: 68.3, travel_speed_mm_s: 5.5, current_a: 131.0,
        voltage_v: 21.3, lateral_offset_mm: 2.1171, height_mm: 6.5154, work_angle_deg: 10.0, weave_width_mm: 2.0,
        bead_area_mm2: 14.466, consumable_mass_g: 13.2416, arc_time_s: 21.8373, rescan_after: true}
      total_consumable_mass_g: 64.6892
      total_arc_time_s: 127.7483
recorded:
  first_schedule_passes: 4
  schedules_published: 3
  job_passes_planned: [4]
  date: 2026-12-13 18:01 UTC
  commit: 2c01554
  command: weld regress record --only short_job
