"""Unit conversions between ROS messages (SI, REP-103) and welding units.

Pure algorithm code works in mm, deg, mm/s, g and s; messages carry m, rad, m/s
and kg. Only the conversions module and the RSI bridge call these.
"""

import math

MM_PER_M = 1000.0
G_PER_KG = 1000.0


def m_to_mm(value_m: float) -> float:
    """Convert metres to millimetres."""
    return value_m * MM_PER_M


def mm_to_m(value_mm: float) -> float:
    """Convert millimetres to metres."""
    return value_mm / MM_PER_M


def rad_to_deg(value_rad: float) -> float:
    """Convert radians to degrees."""
    return math.degrees(value_rad)


def deg_to_rad(value_deg: float) -> float:
    """Convert degrees to radians."""
    return math.radians(value_deg)
