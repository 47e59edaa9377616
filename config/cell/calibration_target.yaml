# The checkerboard for the camera and hand-eye calibration (weld calibrate collect),
# and where it lies in the cell. Format: weld_localization.calibration_views.
# Inner corners: one count even, one odd (the board's orientation shows in an image).
# pose_kuka: {T} in base (X, Y, Z mm, A, B, C deg): origin at the first inner corner
# (beside the black outer corner square), X along a row, Z into the board (face up: Z
# down). Measure it on the cell by touching the first corners with the TCP: the views
# are aimed with it and the nominal hand-eye, good to millimetres is enough.
columns: 9
rows: 6
square_mm: 20.0
margin_mm: 15.0
pose_kuka: [200.0, 345.0, -57.7, -90.0, 0.0, 180.0]
