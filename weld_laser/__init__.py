"""Laser inspection: groove features per profile, seam scan, start/end detection.

Pure modules: :mod:`weld_laser.profile_features` (one profile),
:mod:`weld_laser.seam_scan` (a scan along the seam), :mod:`weld_laser.synthetic`
(profiles of a known groove) and :mod:`weld_laser.bag_profiles` (offline
profile readers). The node is :mod:`weld_laser.laser_profiler_node`; message
conversion lives in :mod:`weld_laser.conversions`; ``weld measure`` in
:mod:`weld_laser.cli`.
"""
