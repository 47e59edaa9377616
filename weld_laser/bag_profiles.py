"""Offline laser profiles: from a rosbag2 (MCAP or sqlite3) PointCloud2 topic or an .npz (pure).

No rclpy: bags are read with rosbags (``rosbags.rosbag2.Reader`` and the
typestore's ``deserialize_cdr``) and the cloud bytes are parsed by
:func:`weld_core.pointcloud.parse_profile_bytes`, the same parser the live
node uses.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from weld_core.errors import WeldError
from weld_core.pointcloud import ConversionError, parse_profile_bytes

DEFAULT_TOPIC = '/scancontrol_pointcloud'


class ProfileSourceError(WeldError):
    """A profile file cannot be read (missing, wrong format, no such topic, bad shape)."""


@dataclass(frozen=True)
class OfflineProfile:
    """One profile read from a file.

    Attributes:
        index: Position in the file (0-based).
        stamp_s: Header stamp (bag) or the index (npz), s.
        x_mm: Across the laser line, mm (NaN invalid).
        z_mm: Distance from the sensor, mm (NaN invalid).
    """

    index: int
    stamp_s: float
    x_mm: np.ndarray
    z_mm: np.ndarray


def read_npz_profiles(path: str | Path) -> Iterator[OfflineProfile]:
    """Profiles of an .npz whose array ``points`` is (M, N, 2): x and z in mm, NaN/inf invalid.

    Raises:
        ProfileSourceError: Unreadable file, no ``points`` array, or a wrong shape.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            if 'points' not in data.files:
                raise ProfileSourceError(f'{path}: no array "points" (arrays: {data.files})')
            points = np.asarray(data['points'], dtype=float)
    except (OSError, ValueError) as exc:
        raise ProfileSourceError(f'{path}: cannot read as .npz: {exc}') from exc
    if points.ndim != 3 or points.shape[2] != 2:
        raise ProfileSourceError(f'{path}: "points" has shape {points.shape}, expected (M, N, 2)')
    for i, profile in enumerate(points):
        x, z = profile[:, 0].copy(), profile[:, 1].copy()
        bad = ~(np.isfinite(x) & np.isfinite(z))
        x[bad] = np.nan
        z[bad] = np.nan
        yield OfflineProfile(i, float(i), x, z)


def read_bag_profiles(path: str | Path, topic: str = DEFAULT_TOPIC) -> Iterator[OfflineProfile]:
    """Profiles of a rosbag2 folder (or the folder of a given .mcap) on a PointCloud2 topic.

    Raises:
        ProfileSourceError: Not a bag, no such topic, the topic is not
            PointCloud2, or a cloud whose layout cannot be parsed.
    """
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    bag = Path(path)
    if bag.is_file():
        bag = bag.parent
    _check_damage(bag)
    store = get_typestore(Stores.ROS2_JAZZY)
    try:
        reader = Reader(bag)
        reader.open()
    except Exception as exc:  # rosbags raises its own ReaderError and OSErrors
        raise ProfileSourceError(f'{path}: not a readable rosbag2: {exc}') from exc
    try:
        yield from _bag_profiles(reader, store, path, topic)
    except ProfileSourceError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged chunk fails in rosbags or mcap
        raise ProfileSourceError(f'{path}: damaged bag ({type(exc).__name__}: {exc})') from None
    finally:
        reader.close()


_MCAP_MAGIC = b'\x89MCAP0\r\n'


def _check_damage(bag: Path) -> None:
    """Errors a rosbags reader would give less clearly: no metadata, a cut MCAP file."""
    if not (bag / 'metadata.yaml').is_file():
        raise ProfileSourceError(f'{bag}: no metadata.yaml (not a complete rosbag2 folder; '
                                 'weld bag reindex writes one)')
    for mcap in sorted(bag.glob('*.mcap')):
        try:
            with open(mcap, 'rb') as stream:
                head = stream.read(len(_MCAP_MAGIC))
                stream.seek(max(0, mcap.stat().st_size - len(_MCAP_MAGIC)))
                tail = stream.read()
        except OSError as exc:
            raise ProfileSourceError(f'{mcap}: cannot read ({exc.strerror})') from None
        if head != _MCAP_MAGIC:
            raise ProfileSourceError(f'{mcap}: damaged bag: not an MCAP file (bad magic)')
        if tail != _MCAP_MAGIC:
            raise ProfileSourceError(f'{mcap}: truncated (no MCAP footer: cut while written or '
                                     'copied); weld bag reindex recovers its whole chunks')


def _bag_profiles(reader, store, path, topic: str) -> Iterator[OfflineProfile]:
    """Profiles of an open rosbags Reader's PointCloud2 ``topic``."""
    connections = [c for c in reader.connections if c.topic == topic]
    if not connections:
        topics = sorted({c.topic for c in reader.connections})
        raise ProfileSourceError(f'{path}: no topic {topic!r} (topics: {", ".join(topics)})')
    wrong = [c.msgtype for c in connections if c.msgtype != 'sensor_msgs/msg/PointCloud2']
    if wrong:
        raise ProfileSourceError(f'{path}: topic {topic!r} is {wrong[0]}, not PointCloud2')
    for i, (connection, _, raw) in enumerate(reader.messages(connections=connections)):
        msg = store.deserialize_cdr(raw, connection.msgtype)
        fields = {f.name: (int(f.offset), int(f.datatype)) for f in msg.fields}
        try:
            x, z = parse_profile_bytes(msg.data, fields, msg.width, msg.height,
                                       msg.point_step, bool(msg.is_bigendian))
        except ConversionError as exc:
            raise ProfileSourceError(f'{path}: message {i} on {topic}: {exc}') from exc
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        yield OfflineProfile(i, stamp, x, z)


def read_profiles(path: str | Path, topic: str = DEFAULT_TOPIC) -> Iterator[OfflineProfile]:
    """Profiles of an .npz file or a rosbag2 (folder, or its .mcap/.db3 file).

    Raises:
        ProfileSourceError: Missing path or unknown format (see the readers).
    """
    p = Path(path)
    if not p.exists():
        raise ProfileSourceError(f'{path}: no such file or folder')
    if p.suffix == '.npz':
        return read_npz_profiles(p)
    if p.is_dir() or p.suffix in ('.mcap', '.db3', '.yaml'):
        return read_bag_profiles(p, topic)
    raise ProfileSourceError(f'{path}: not an .npz file or a rosbag2 folder')
