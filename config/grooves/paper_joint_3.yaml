# Joint 3 of Loukas et al. 2022, Table 3.6 (measured after vision/human error compensation).
thickness_mm: 9.87
groove_angle_deg: 91.60
root_gap_mm: 2.22
root_face_mm: 2.06
length_mm: 300.0
