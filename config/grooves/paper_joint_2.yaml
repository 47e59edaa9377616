# Joint 2 of Loukas et al. 2022, Table 3.6 (measured after vision/human error compensation).
thickness_mm: 15.10
groove_angle_deg: 86.81
root_gap_mm: 2.10
root_face_mm: 1.57
length_mm: 300.0
