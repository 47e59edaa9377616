"""Pure parsing of PointCloud2 byte layouts into laser profiles (no message types).

Both :func:`weld_core.conversions.pointcloud2_to_profile` (live messages) and the
offline bag readers (rosbags-deserialised messages) call
:func:`parse_profile_bytes`, so the byte layout is read in one place.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from weld_core.errors import WeldError
from weld_core.units import MM_PER_M

#: sensor_msgs/PointField datatype code of FLOAT32.
POINTFIELD_FLOAT32 = 7


class ConversionError(WeldError, ValueError):
    """A message cannot be converted (wrong layout, encoding or size)."""


def parse_profile_bytes(data: bytes | bytearray | memoryview | np.ndarray,
                        fields: Mapping[str, tuple[int, int]], width: int, height: int,
                        point_step: int, is_bigendian: bool) -> tuple[np.ndarray, np.ndarray]:
    """Profile arrays x and z in mm from the raw bytes of a PointCloud2 (metres).

    Reads any float32 x/z layout by the field offsets (the scanCONTROL driver's
    32-byte PCL layout, or a packed 12/16-byte one). Points with a non-finite
    x or z (the driver marks invalid points +inf) become NaN in both arrays.

    Args:
        data: The cloud's ``data`` bytes.
        fields: Field name -> ``(offset_bytes, datatype)`` (sensor_msgs/PointField codes).
        width: Points per row.
        height: Rows (1 for a laser profile).
        point_step: Bytes per point.
        is_bigendian: Byte order of the data.

    Returns:
        ``(x_mm, z_mm)``, float64 arrays of ``width * height`` points: x across
        the laser line and z the distance from the sensor, profiler frame, mm.

    Raises:
        ConversionError: Missing x/z fields, a non-float32 type, or a data size
            that does not match ``width * height * point_step``.
    """
    for name in ('x', 'z'):
        if name not in fields:
            raise ConversionError(f'PointCloud2 has no field {name!r} '
                                  f'(fields: {sorted(fields)})')
        if fields[name][1] != POINTFIELD_FLOAT32:
            raise ConversionError(f'PointCloud2 field {name!r} is not float32')
    n = int(width) * int(height)
    raw = np.ascontiguousarray(data).reshape(-1).view(np.uint8) if isinstance(data, np.ndarray) \
        else np.frombuffer(data, dtype=np.uint8)
    if point_step < 8 or raw.size != n * point_step:
        raise ConversionError(f'PointCloud2 data is {raw.size} bytes, expected '
                              f'{n} points x {point_step} bytes')
    for name in ('x', 'z'):
        if fields[name][0] < 0 or fields[name][0] + 4 > point_step:
            raise ConversionError(f'PointCloud2 field {name!r} at offset {fields[name][0]} '
                                  f'does not fit a {point_step}-byte point')
    order = '>' if is_bigendian else '<'
    dtype = np.dtype({'names': ['x', 'z'], 'formats': [order + 'f4', order + 'f4'],
                      'offsets': [fields['x'][0], fields['z'][0]], 'itemsize': point_step})
    points = np.frombuffer(raw, dtype=dtype, count=n)
    x = points['x'].astype(np.float64) * MM_PER_M
    z = points['z'].astype(np.float64) * MM_PER_M
    invalid = ~(np.isfinite(x) & np.isfinite(z))
    x[invalid] = np.nan
    z[invalid] = np.nan
    return x, z
