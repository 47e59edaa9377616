# Joint 1 of Loukas et al. 2022, Table 3.6 (measured after vision/human error compensation).
thickness_mm: 15.28
groove_angle_deg: 87.60
root_gap_mm: 2.09
root_face_mm: 1.80
length_mm: 300.0
