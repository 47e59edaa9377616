# The reference paper's joint 1 alone (paper_three_joints.yaml's first joint, same
# pose and groove): the job test that welds a paper joint to its cap (14 passes).
# Same conventions as paper_three_joints.yaml.
scene:
  name: paper_joint_1
  seed: 2022
  qr_max_offset_mm: 3.0
  qr_max_angle_deg: 3.0
joints:
  - sequence: 1
    name: joint_1
    pose: {x_mm: 352.0, y_mm: 15.0, z_mm: -36.9, a_deg: -1.24, b_deg: 2.39, c_deg: -1.78}
    groove: {thickness_mm: 15.28, groove_angle_deg: 87.60, root_gap_mm: 2.09,
             root_face_mm: 1.80, length_mm: 300.0}
    plate_width_mm: 85.0
    backing_thickness_mm: 6.0
    qr: {edge_mm: 60.1}
