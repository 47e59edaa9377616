# The reference paper's three joints (Loukas et al. 2022, Table 3.2 / 3.6 features),
# all in the cell at once. The paper welded them one at a time at about the same
# spot (QR origins x 370-385, y 198-219, z -15..-30 mm); here they lie side by side
# within the KR3 R540's reach, each tilted like the paper's initial poses (Table 3.7).
#
# pose: the TRUE seam frame {S} in base (KUKA X, Y, Z mm; A, B, C deg = Rz Ry Rx):
#   origin at the root middle on the back surface at the joint start, Y along the
#   seam, Z up, X toward the second plate (where the QR code sits).
# calibration_target: the checkerboard lying on the table for commissioning's camera
#   and hand-eye calibration (config/cell/calibration_target.yaml says the same).
# qr: edge_mm is the symbol without quiet zone; the placement error is drawn from
#   the seed within scene.qr_max_offset_mm / qr_max_angle_deg unless given here
#   (offset_x_mm, offset_y_mm, angle_deg).
scene:
  name: paper_three_joints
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
  - sequence: 2
    name: joint_2
    pose: {x_mm: 352.0, y_mm: -320.0, z_mm: -35.6, a_deg: -1.49, b_deg: -0.66, c_deg: -0.45}
    groove: {thickness_mm: 15.10, groove_angle_deg: 86.81, root_gap_mm: 2.10,
             root_face_mm: 1.57, length_mm: 300.0}
    plate_width_mm: 85.0
    backing_thickness_mm: 6.0
    qr: {edge_mm: 60.1}
  - sequence: 3
    name: joint_3
    pose: {x_mm: 172.0, y_mm: -150.0, z_mm: -29.9, a_deg: 3.01, b_deg: 2.75, c_deg: -0.91}
    groove: {thickness_mm: 9.87, groove_angle_deg: 91.60, root_gap_mm: 2.22,
             root_face_mm: 2.06, length_mm: 300.0}
    plate_width_mm: 85.0
    backing_thickness_mm: 6.0
    qr: {edge_mm: 60.1}
calibration_target:
  columns: 9
  rows: 6
  square_mm: 20.0
  margin_mm: 15.0
  pose_kuka: [200.0, 345.0, -57.7, -90.0, 0.0, 180.0]
