# One short, thin joint: the end-to-end test's scene (a few passes, a few minutes
# of sim time). Same conventions as paper_three_joints.yaml.
scene:
  name: short_joint
  seed: 7
  qr_max_offset_mm: 3.0
  qr_max_angle_deg: 3.0
joints:
  - sequence: 1
    name: short_1
    pose: {x_mm: 352.0, y_mm: 60.0, z_mm: -30.0, a_deg: 2.0, b_deg: 1.5, c_deg: -1.0}
    groove: {thickness_mm: 8.5, groove_angle_deg: 70.0, root_gap_mm: 1.5,
             root_face_mm: 1.5, length_mm: 120.0}
    plate_width_mm: 85.0
    backing_thickness_mm: 6.0
    qr: {edge_mm: 60.1}           # the cell's standard marker (qr_localizer marker_size_mm)
