"""rosbag2-layout MCAP bags: write them crash-safe, read them back, recover them.

A bag is a folder holding ``metadata.yaml`` (rosbag2 metadata version 9, the
version Jazzy's rosbag2 writes: ``rosbag2_storage/bag_metadata.hpp`` on the
jazzy branch, QoS profiles as a YAML list with policy names) beside one or
more ``<bag>_<n>.mcap`` files (profile ``ros2``, CDR messages, ``ros2msg``
schemas, channel metadata ``offered_qos_profiles`` and ``topic_type_hash``
as rosbag2_storage_mcap writes them). rosbags, ``ros2 bag`` and Foxglove read
them.

Crash safety (a recorder killed with SIGKILL leaves a readable bag):

* the writer flushes its MCAP chunk every ``flush_s`` (so at most that much
  is lost to a kill) and splits to a new file every ``split_s``;
* a split file is finished (summary and footer) before the next one starts,
  and ``metadata.yaml`` is rewritten atomically (write + rename) at every
  flush, listing the finished files only, so the bag on disk is at all times
  a complete rosbag2 bag that rosbags and ``ros2 bag`` read;
* the file still being written when the process died has no summary or
  footer: :func:`read_bag` and :func:`bag_info` recover its records with a
  streaming read, and :func:`reindex` rewrites it as a complete file and
  lists it in ``metadata.yaml`` (as ``ros2 bag reindex`` does).

Pure module: no rclpy; messages are CDR bytes, timestamps ns since the epoch.
"""

from __future__ import annotations

import os
import re
import struct
import sys
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from weld_core.errors import WeldError
from weld_core.files import write_text_atomic

#: rosbag2 metadata version written (Jazzy's BagMetadata::version).
METADATA_VERSION = 9
#: Metadata versions this reader accepts (rosbag2 Jazzy reads 1..9).
READABLE_METADATA_VERSIONS = range(4, 10)
METADATA_FILE = 'metadata.yaml'
MCAP_MAGIC = b'\x89MCAP0\r\n'
#: ``custom_data`` key holding the writer's state: ``recording`` or ``closed``.
STATE_KEY = 'weld.state'
LIBRARY = 'weld_automation bag'
#: MCAP chunk compressions the writer offers (name -> mcap's CompressionType).
CHUNK_COMPRESSION = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD,
                     'lz4': CompressionType.LZ4}

# QoS "infinite" durations as rclpy/rmw print them (RMW_DURATION_INFINITE).
_INFINITE = QosTime(sec=9223372036, nsec=854775807)


class BagError(WeldError):
    """A bag cannot be written or read; the message names the bag and the problem."""


class BagCorruptError(BagError):
    """A bag's files or metadata are damaged beyond what recovery can read."""


class BagMessage(NamedTuple):
    """One recorded message.

    Attributes:
        topic: Topic name.
        msgtype: Message type, e.g. ``sensor_msgs/msg/PointCloud2``.
        stamp_ns: Receive time (the recorder's clock), ns since the epoch.
        data: The CDR-serialised message, as rclpy serialises it.
    """

    topic: str
    msgtype: str
    stamp_ns: int
    data: bytes


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag.

    Attributes:
        name: Topic name.
        msgtype: Message type.
        message_count: Messages recorded.
        qos_profiles: Offered QoS of the publishers when recorded.
    """

    name: str
    msgtype: str
    message_count: int
    qos_profiles: tuple[Qos, ...] = ()


@dataclass(frozen=True)
class BagInfo:
    """What ``weld bag info`` shows.

    Attributes:
        path: The bag folder.
        metadata_version: Version in metadata.yaml (0 when it is missing).
        storage: Storage identifier (``mcap``).
        start_ns: First message stamp, ns since the epoch (0 if empty).
        end_ns: Last message stamp, ns (0 if empty).
        message_count: Messages in the bag.
        topics: Topics, sorted by name.
        files: The bag's MCAP files (names relative to the folder).
        size_bytes: Size of the folder's files, bytes.
        state: ``closed`` (finished cleanly), ``recovered`` (written by a
            recorder that died; read by streaming the unfinished file) or
            ``reindexed`` (recovered and rewritten by :func:`reindex`).
        recovered_files: Files read without a summary (unfinished).
        ros_distro: ``ros_distro`` of the metadata.
    """

    path: Path
    metadata_version: int
    storage: str
    start_ns: int
    end_ns: int
    message_count: int
    topics: tuple[TopicSummary, ...]
    files: tuple[str, ...]
    size_bytes: int
    state: str
    recovered_files: tuple[str, ...] = ()
    ros_distro: str = ''

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message, s."""
        return max(0, self.end_ns - self.start_ns) * 1e-9

    def to_dict(self) -> dict:
        """JSON-ready form (``weld bag info --json``)."""
        return {
            'path': str(self.path), 'metadata_version': self.metadata_version,
            'storage': self.storage, 'state': self.state,
            'start_ns': self.start_ns, 'end_ns': self.end_ns, 'duration_s': self.duration_s,
            'message_count': self.message_count, 'size_bytes': self.size_bytes,
            'files': list(self.files), 'recovered_files': list(self.recovered_files),
            'ros_distro': self.ros_distro,
            'topics': [{'name': t.name, 'type': t.msgtype, 'message_count': t.message_count,
                        'qos': dump_qos_v9(list(t.qos_profiles))} for t in self.topics],
        }


# --- QoS --------------------------------------------------------------------------------

def make_qos(reliable: bool = True, transient_local: bool = False, depth: int = 10,
             keep_all: bool = False) -> Qos:
    """A QoS profile record (rosbags' ``Qos``) with rmw's defaults for the rest."""
    return Qos(history=QosHistory.KEEP_ALL if keep_all else QosHistory.KEEP_LAST, depth=depth,
               reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               durability=(QosDurability.TRANSIENT_LOCAL if transient_local
                           else QosDurability.VOLATILE),
               deadline=_INFINITE, lifespan=_INFINITE, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=_INFINITE, avoid_ros_namespace_conventions=False)


def playback_qos(offered: Sequence[Qos], default_depth: int = 10) -> Qos:
    """The QoS to replay a topic with, from the publishers' offered QoS when recorded.

    As rosbag2's player: reliable only if every recorded publisher was,
    transient local ("latched") only if every one was; no profiles gives
    reliable, volatile.
    """
    if not offered:
        return make_qos(depth=default_depth)
    reliable = all(q.reliability != QosReliability.BEST_EFFORT for q in offered)
    latched = all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offered)
    depth = max([q.depth for q in offered if q.depth > 0] or [default_depth])
    return make_qos(reliable=reliable, transient_local=latched, depth=depth)


def _qos_yaml(profiles: Sequence[Qos]) -> str:
    if not profiles:
        return ''
    return yaml.safe_dump(dump_qos_v9(list(profiles)), sort_keys=False,
                          default_flow_style=False).strip()


# --- message definitions -------------------------------------------------------------------

def _share_roots() -> list[Path]:
    roots = [Path(p) / 'share' for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
             if p]
    roots.append(Path(sys.prefix) / 'share')
    return [r for r in dict.fromkeys(roots) if r.is_dir()]


class MessageDefinitions:
    """ros2msg definitions and RIHS01 hashes of message types, as rosbag2 stores them.

    Standard types come from rosbags' Jazzy typestore; others (our
    ``weld_interfaces``) are read from ``share/<package>/msg/*.msg`` of the
    installed packages (the ament index), as rosbag2's recorder does.
    """

    def __init__(self, share_roots: Sequence[Path] | None = None) -> None:
        """Create the lookup; ``share_roots`` defaults to the ament prefixes' ``share``."""
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._roots = list(share_roots) if share_roots is not None else _share_roots()
        self._loaded: set[str] = set()
        self._cache: dict[str, tuple[str, str]] = {}

    def _load_package(self, package: str) -> bool:
        if package in self._loaded:
            return False
        self._loaded.add(package)
        types = {}
        for root in self._roots:
            for path in sorted((root / package / 'msg').glob('*.msg')):
                name = f'{package}/msg/{path.stem}'
                if name not in self._typestore.fielddefs:
                    types.update(get_types_from_msg(path.read_text(encoding='utf-8'), name))
        if types:
            self._typestore.register(types)
        return bool(types)

    def definition(self, msgtype: str) -> tuple[str, str]:
        """``(ros2msg text with dependencies, RIHS01 hash)`` of a type; ``('', '')`` if unknown.

        An unknown type is still recordable (rosbag2 does the same): readers
        then get raw bytes without a schema.
        """
        if msgtype in self._cache:
            return self._cache[msgtype]
        result = ('', '')
        for _ in range(16):  # each round loads one missing package
            try:
                text, _ = self._typestore.generate_msgdef(msgtype, ros_version=2)
                result = (text, self._typestore.hash_rihs01(msgtype))
                break
            except Exception as error:  # noqa: BLE001 - rosbags raises several kinds
                missing = _missing_package(msgtype, error, self._typestore.fielddefs)
                if missing is None or not self._load_package(missing):
                    break
        self._cache[msgtype] = result
        return result


def _missing_package(msgtype: str, error: Exception, known) -> str | None:
    if msgtype not in known:
        return msgtype.split('/')[0]
    match = re.search(r"([A-Za-z0-9_]+)/(?:msg/)?[A-Za-z0-9_]+", str(error))
    return match.group(1) if match else None


# --- metadata ------------------------------------------------------------------------------

@dataclass
class _FileStats:
    name: str
    start_ns: int = 2**63 - 1
    end_ns: int = 0
    count: int = 0
    topic_counts: dict[str, int] = field(default_factory=dict)

    def add(self, topic: str, stamp_ns: int) -> None:
        self.start_ns = min(self.start_ns, stamp_ns)
        self.end_ns = max(self.end_ns, stamp_ns)
        self.count += 1
        self.topic_counts[topic] = self.topic_counts.get(topic, 0) + 1


def _metadata_dict(files: Sequence[_FileStats], topics: dict[str, tuple[str, tuple[Qos, ...], str]],
                   custom_data: dict[str, str]) -> dict:
    counted = [f for f in files if f.count]
    start = min((f.start_ns for f in counted), default=0)
    end = max((f.end_ns for f in counted), default=0)
    counts: dict[str, int] = {}
    for f in files:
        for topic, n in f.topic_counts.items():
            counts[topic] = counts.get(topic, 0) + n
    return {'rosbag2_bagfile_information': {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': max(0, end - start)},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f.count for f in files),
        'topics_with_message_count': [
            {'topic_metadata': {'name': name, 'type': msgtype, 'serialization_format': 'cdr',
                                'offered_qos_profiles': dump_qos_v9(list(qos)),
                                'type_description_hash': rihs01},
             'message_count': counts.get(name, 0)}
            for name, (msgtype, qos, rihs01) in topics.items()],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.name for f in files],
        'files': [{'path': f.name,
                   'starting_time': {'nanoseconds_since_epoch': f.start_ns if f.count else 0},
                   'duration': {'nanoseconds': max(0, f.end_ns - f.start_ns) if f.count else 0},
                   'message_count': f.count} for f in files],
        'custom_data': dict(custom_data) or None,
        'ros_distro': os.environ.get('ROS_DISTRO', 'jazzy'),
    }}


def _dump_metadata(path: Path, metadata: dict) -> None:
    write_text_atomic(path / METADATA_FILE,
                  yaml.safe_dump(metadata, sort_keys=False, default_flow_style=False))


# --- writer --------------------------------------------------------------------------------

class BagWriter:
    """Writes a rosbag2 MCAP bag, crash-safe (see the module docstring). Thread-safe.

    Example::

        with BagWriter(path) as bag:
            bag.add_topic('/chatter', 'std_msgs/msg/String', [make_qos()])
            bag.write('/chatter', stamp_ns, cdr_bytes)
    """

    def __init__(self, path: Path | str, *, split_s: float = 10.0,
                 split_bytes: int = 256 * 2**20, flush_s: float = 1.0,
                 chunk_bytes: int = 2**20, custom_data: dict[str, str] | None = None,
                 definitions: MessageDefinitions | None = None,
                 compression: str = 'none') -> None:
        """Prepare a bag at ``path`` (a folder that must not exist yet).

        Args:
            path: The bag folder to create.
            split_s: Start a new MCAP file after this much wall time, s.
            split_bytes: ... or once the file holds this many bytes.
            flush_s: Finish the current chunk and flush it to disk at least
                this often while messages arrive, s (the most a kill loses).
            chunk_bytes: MCAP chunk size, bytes.
            custom_data: rosbag2 ``custom_data`` (string to string).
            definitions: Message definition lookup (shared between bags).
            compression: MCAP chunk compression, ``none``, ``zstd`` or ``lz4``
                (both read by rosbag2_storage_mcap, rosbags and Foxglove; the
                bag stays uncompressed at the rosbag2 level, as ``ros2 bag
                record --storage-preset-profile zstd_fast`` writes it).

        Raises:
            BagError: The folder exists or a parameter is out of range.
        """
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'bag {self.path} exists already; not overwriting it')
        if split_s <= 0 or flush_s <= 0 or split_bytes <= 0 or chunk_bytes <= 0:
            raise BagError('split_s, split_bytes, flush_s and chunk_bytes must be > 0')
        if compression not in CHUNK_COMPRESSION:
            raise BagError(f'compression {compression!r} is not one of '
                           f'{", ".join(CHUNK_COMPRESSION)}')
        self._compression = CHUNK_COMPRESSION[compression]
        self._split_s = split_s
        self._split_bytes = split_bytes
        self._flush_s = flush_s
        self._chunk_bytes = chunk_bytes
        self._custom = {k: str(v) for k, v in (custom_data or {}).items()}
        self._definitions = definitions or MessageDefinitions()
        self._lock = threading.RLock()
        self._topics: dict[str, tuple[str, tuple[Qos, ...], str]] = {}
        self._schema_text: dict[str, str] = {}
        self._done: list[_FileStats] = []
        self._file: _FileStats | None = None
        self._stream = None
        self._mcap: Writer | None = None
        self._channels: dict[str, int] = {}
        self._opened_at = 0.0
        self._flushed_at = 0.0
        self._dirty = False
        self._closed = False

    # -- lifecycle
    def open(self) -> BagWriter:
        """Create the folder, the first MCAP file and metadata.yaml."""
        try:
            self.path.mkdir(parents=True)
        except FileExistsError:
            raise BagError(f'bag {self.path} exists already; not overwriting it') from None
        except OSError as error:
            raise BagError(f'cannot create bag {self.path}: {error.strerror}') from None
        with self._lock:
            self._start_file()
            self._write_metadata('recording')
        return self

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def topics(self) -> dict[str, str]:
        """Topics added so far: name -> type."""
        with self._lock:
            return {name: t[0] for name, t in self._topics.items()}

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        with self._lock:
            return sum(f.count for f in self._done) + (self._file.count if self._file else 0)

    def add_topic(self, topic: str, msgtype: str, qos_profiles: Sequence[Qos] = ()) -> None:
        """Declare a topic before writing its messages (again: ignored if same type).

        Raises:
            BagError: The topic was added with another type, or the bag is closed.
        """
        with self._lock:
            self._check_open()
            if topic in self._topics:
                if self._topics[topic][0] != msgtype:
                    raise BagError(f'topic {topic} already recorded as {self._topics[topic][0]}, '
                                   f'not {msgtype}')
                return
            text, rihs01 = self._definitions.definition(msgtype)
            self._schema_text[msgtype] = text
            self._topics[topic] = (msgtype, tuple(qos_profiles), rihs01)
            self._register_channel(topic)
            self._dirty = True

    def write(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialised message (flushing/splitting when due).

        Raises:
            BagError: Unknown topic (call add_topic first) or closed bag.
        """
        with self._lock:
            self._check_open()
            channel = self._channels.get(topic)
            if channel is None:
                raise BagError(f'topic {topic} was not added to bag {self.path}')
            self._mcap.add_message(channel, log_time=stamp_ns, data=bytes(data),
                                   publish_time=stamp_ns, sequence=self._file.count)
            self._file.add(topic, stamp_ns)
            self._dirty = True
            self.poll()

    def poll(self) -> None:
        """Flush, split or rewrite metadata if due; call it from a timer when idle."""
        with self._lock:
            if self._closed or self._mcap is None:
                return
            now = time.monotonic()
            if now - self._opened_at >= self._split_s or self._stream.tell() >= self._split_bytes:
                if self._file.count:
                    self._finish_file()
                    self._start_file()
                    self._write_metadata('recording')
                    return
            if self._dirty and now - self._flushed_at >= self._flush_s:
                self.flush()

    def flush(self) -> None:
        """Write the pending chunk to disk and rewrite metadata.yaml now."""
        with self._lock:
            if self._closed or self._mcap is None:
                return
            self._mcap.flush()
            self._flushed_at = time.monotonic()
            self._write_metadata('recording')
            self._dirty = False

    def close(self) -> None:
        """Finish the last file and write the final metadata.yaml (idempotent)."""
        with self._lock:
            if self._closed or self._mcap is None:
                self._closed = True
                return
            if self._file.count or not self._done:
                self._finish_file()
            else:  # an empty last file after a split: drop it
                self._mcap.finish()
                self._stream.close()
                (self.path / self._file.name).unlink(missing_ok=True)
            self._mcap = None
            self._file = None
            self._closed = True
            self._write_metadata('closed')

    # -- internals
    def _check_open(self) -> None:
        if self._closed or self._mcap is None:
            raise BagError(f'bag {self.path} is not open')

    def _start_file(self) -> None:
        index = len(self._done)
        self._file = _FileStats(f'{self.path.name}_{index}.mcap')
        self._stream = open(self.path / self._file.name, 'xb')
        self._mcap = Writer(self._stream, chunk_size=self._chunk_bytes,
                            compression=self._compression)
        self._mcap.start(profile='ros2', library=LIBRARY)
        self._channels = {}
        self._schemas: dict[str, int] = {}
        for topic in self._topics:
            self._register_channel(topic)
        self._opened_at = self._flushed_at = time.monotonic()

    def _register_channel(self, topic: str) -> None:
        msgtype, qos, rihs01 = self._topics[topic]
        if msgtype not in self._schemas:
            text = self._schema_text.get(msgtype, '')
            self._schemas[msgtype] = self._mcap.register_schema(
                name=msgtype, encoding='ros2msg' if text else '', data=text.encode())
        self._channels[topic] = self._mcap.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self._schemas[msgtype],
            metadata={'offered_qos_profiles': _qos_yaml(qos), 'topic_type_hash': rihs01})

    def _finish_file(self) -> None:
        # The per-file rosbag2 metadata record, as rosbag2_storage_mcap writes it.
        meta = _metadata_dict([self._file], self._topics, self._custom)
        self._mcap.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(
            meta['rosbag2_bagfile_information'], sort_keys=False)})
        self._mcap.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        self._done.append(self._file)

    def _write_metadata(self, state: str) -> None:
        custom = dict(self._custom)
        custom[STATE_KEY] = state
        _dump_metadata(self.path, _metadata_dict(self._done, self._topics, custom))


# --- reader --------------------------------------------------------------------------------

def _load_metadata(path: Path) -> dict | None:
    meta_path = path / METADATA_FILE
    if not meta_path.exists():
        return None
    try:
        data = yaml.safe_load(meta_path.read_text(encoding='utf-8'))
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        raise BagCorruptError(f'{meta_path}: not valid YAML ({error})') from None
    info = data.get('rosbag2_bagfile_information') if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise BagCorruptError(f'{meta_path}: no rosbag2_bagfile_information mapping')
    version = info.get('version')
    if version not in READABLE_METADATA_VERSIONS:
        raise BagCorruptError(f'{meta_path}: metadata version {version!r} is not one of '
                              f'{READABLE_METADATA_VERSIONS.start}..'
                              f'{READABLE_METADATA_VERSIONS.stop - 1}')
    storage = info.get('storage_identifier')
    if storage != 'mcap':
        raise BagError(f'{meta_path}: storage {storage!r} is not supported (only mcap)')
    if not isinstance(info.get('relative_file_paths', []), list):
        raise BagCorruptError(f'{meta_path}: relative_file_paths is not a list')
    return info


def _file_index(name: str) -> tuple[int, str]:
    match = re.search(r'_(\d+)\.mcap$', name)
    return (int(match.group(1)) if match else -1, name)


def _bag_files(path: Path, info: dict | None) -> tuple[list[str], list[str]]:
    """(files listed in the metadata, unlisted .mcap files in the folder)."""
    listed = [str(p) for p in (info or {}).get('relative_file_paths', []) or []]
    present = sorted((p.name for p in path.glob('*.mcap')), key=_file_index)
    extra = [name for name in present if name not in listed]
    return listed, extra


def _is_complete(file_path: Path) -> bool:
    try:
        size = file_path.stat().st_size
        if size < 2 * len(MCAP_MAGIC) + 9:
            return False
        with open(file_path, 'rb') as stream:
            if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise BagCorruptError(f'{file_path}: not an MCAP file (bad magic)')
            stream.seek(-len(MCAP_MAGIC), os.SEEK_END)
            return stream.read() == MCAP_MAGIC
    except OSError as error:
        raise BagError(f'{file_path}: cannot read ({error.strerror})') from None


_READ_ERRORS = (McapError, struct.error, ValueError, EOFError, KeyError, IndexError,
                UnicodeDecodeError, MemoryError, RuntimeError, OSError)
try:   # chunk decompression errors (zstd, lz4) of a damaged chunk
    from zstandard import ZstdError
    _READ_ERRORS += (ZstdError,)
except ImportError:  # pragma: no cover - mcap installs zstandard
    pass


def _iter_file(file_path: Path, topics: set[str] | None,
               salvage: bool) -> Iterator[tuple[BagMessage, Channel]]:
    """Messages of one MCAP file in log-time order; streamed (tolerant) if ``salvage``."""
    with open(file_path, 'rb') as stream:
        if not salvage:
            try:
                reader = make_reader(stream, validate_crcs=True)
                for schema, channel, message in reader.iter_messages(
                        topics=list(topics) if topics is not None else None, log_time_order=True):
                    yield BagMessage(channel.topic, schema.name if schema else '',
                                     message.log_time, message.data), channel
                return
            except _READ_ERRORS as error:
                raise BagCorruptError(f'{file_path}: damaged MCAP ({error}); '
                                      f'try weld bag reindex') from None
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        # Chunks are taken whole (emit_chunks) so that a torn last chunk is dropped
        # as one, never half-parsed.
        reader = StreamReader(stream, emit_chunks=True, record_size_limit=1 << 31)
        records = reader.records
        while True:
            try:
                record = next(records)
                inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) \
                    else [record]
            except StopIteration:
                return
            except _READ_ERRORS:
                return  # the torn end of an unfinished file
            for item in inner:
                if isinstance(item, Schema):
                    schemas[item.id] = item
                elif isinstance(item, Channel):
                    channels[item.id] = item
                elif isinstance(item, Message):
                    channel = channels.get(item.channel_id)
                    if channel is None or (topics is not None and channel.topic not in topics):
                        continue
                    schema = schemas.get(channel.schema_id)
                    yield BagMessage(channel.topic, schema.name if schema else '',
                                     item.log_time, item.data), channel


def _resolve(path: Path | str) -> tuple[Path, dict | None, list[str], list[str]]:
    path = Path(path)
    if path.is_file() and path.suffix == '.mcap':
        return path.parent, None, [], [path.name]
    if not path.is_dir():
        raise BagError(f'no bag at {path} (expected a folder with metadata.yaml and .mcap files)')
    info = _load_metadata(path)
    listed, extra = _bag_files(path, info)
    if not listed and not extra:
        raise BagError(f'{path} holds no .mcap file')
    for name in listed:
        if not (path / name).is_file():
            raise BagCorruptError(f'{path}: metadata.yaml lists {name}, which is missing')
    return path, info, listed, extra


def read_bag(path: Path | str, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Iterate over a bag's messages as ``(topic, msgtype, stamp_ns, data)``.

    Finished files are read through their index in time order; a file left
    unfinished by a recorder that died is streamed up to its last complete
    chunk.

    Args:
        path: The bag folder (or one ``.mcap`` file).
        topics: Only these topics (default: all).

    Raises:
        BagError: No bag there. BagCorruptError: A finished file is damaged.
    """
    folder, _info, listed, extra = _resolve(path)
    wanted = set(topics) if topics is not None else None
    for name in sorted(listed + extra, key=_file_index):
        file_path = folder / name
        complete = _is_complete(file_path)
        for message, _channel in _iter_file(file_path, wanted, salvage=not complete):
            yield message


def verify_bag(path: Path | str) -> int:
    """Read every message of a bag with CRC checks; returns the number of messages.

    The metadata alone cannot show a damaged chunk; this reads (and
    decompresses) all of them, so garbage inside a finished file is found.

    Raises:
        BagError: No bag there. BagCorruptError: A finished file is damaged.
    """
    count = 0
    for _message in read_bag(path):
        count += 1
    return count


def bag_topics(path: Path | str) -> dict[str, tuple[str, tuple[Qos, ...]]]:
    """Topics of a bag: name -> (type, offered QoS when recorded)."""
    return {t.name: (t.msgtype, t.qos_profiles) for t in bag_info(path).topics}


def _topics_from_metadata(info: dict) -> dict[str, TopicSummary]:
    topics = {}
    for entry in info.get('topics_with_message_count', []) or []:
        meta = entry.get('topic_metadata', {})
        try:
            qos = tuple(parse_qos(meta.get('offered_qos_profiles') or []))
        except Exception:  # noqa: BLE001 - a bad QoS entry must not hide the topic
            qos = ()
        topics[meta.get('name', '?')] = TopicSummary(meta.get('name', '?'), meta.get('type', '?'),
                                                    int(entry.get('message_count', 0)), qos)
    return topics


def bag_info(path: Path | str) -> BagInfo:
    """Describe a bag: times, counts per topic, size, whether it was closed cleanly.

    A bag closed cleanly is described from metadata.yaml; a bag left by a
    recorder that died is scanned (its unfinished file streamed).

    Raises:
        BagError: No bag there. BagCorruptError: Damaged metadata or file.
    """
    folder, info, listed, extra = _resolve(path)
    size = sum(p.stat().st_size for p in folder.iterdir() if p.is_file())
    version = int(info['version']) if info else 0
    distro = str(info.get('ros_distro') or '') if info else ''
    custom = (info.get('custom_data') or {}) if info else {}
    files = sorted(listed + extra, key=_file_index)
    incomplete = [name for name in files if not _is_complete(folder / name)]
    state = str(custom.get(STATE_KEY, 'closed'))
    if info is not None and not extra and not incomplete and state in ('closed', 'reindexed'):
        topics = _topics_from_metadata(info)
        start = int(info.get('starting_time', {}).get('nanoseconds_since_epoch', 0))
        duration = int(info.get('duration', {}).get('nanoseconds', 0))
        count = int(info.get('message_count', 0))
        return BagInfo(folder, version, 'mcap', start if count else 0,
                       start + duration if count else 0, count,
                       tuple(sorted(topics.values(), key=lambda t: t.name)), tuple(files), size,
                       state, (), distro)
    # Recorder died (or foreign files): count by reading everything.
    known = _topics_from_metadata(info) if info else {}
    counts: dict[str, int] = {}
    types: dict[str, str] = {}
    qos: dict[str, tuple[Qos, ...]] = {}
    start, end = 2**63 - 1, 0
    for name in files:
        for message, channel in _iter_file(folder / name, None, salvage=name in incomplete):
            counts[message.topic] = counts.get(message.topic, 0) + 1
            types.setdefault(message.topic, message.msgtype)
            if message.topic not in qos:
                try:
                    qos[message.topic] = tuple(parse_qos(
                        channel.metadata.get('offered_qos_profiles', '')))
                except Exception:  # noqa: BLE001
                    qos[message.topic] = ()
            start, end = min(start, message.stamp_ns), max(end, message.stamp_ns)
    summaries = {name: TopicSummary(name, t.msgtype, 0, t.qos_profiles)
                 for name, t in known.items()}
    for topic, n in counts.items():
        summaries[topic] = TopicSummary(topic, types[topic], n,
                                        qos.get(topic) or (known[topic].qos_profiles
                                                           if topic in known else ()))
    total = sum(counts.values())
    return BagInfo(folder, version, 'mcap', start if total else 0, end if total else 0, total,
                   tuple(sorted(summaries.values(), key=lambda t: t.name)), tuple(files), size,
                   'recovered', tuple(incomplete), distro)


def reindex(path: Path | str) -> BagInfo:
    """Make a bag left by a dead recorder complete again (as ``ros2 bag reindex``).

    Every unfinished file is rewritten (salvaged messages into a new file,
    then renamed over the old one) and metadata.yaml is rebuilt from the
    files, so that rosbags and ``ros2 bag`` read all of it. A closed bag is
    left as it is.

    Returns:
        The bag's description after reindexing.

    Raises:
        BagError: No bag there. BagCorruptError: A finished file is damaged.
    """
    folder, info, listed, extra = _resolve(path)
    files = sorted(listed + extra, key=_file_index)
    incomplete = [name for name in files if not _is_complete(folder / name)]
    custom = dict((info or {}).get('custom_data') or {})
    if info is not None and not extra and not incomplete and \
            custom.get(STATE_KEY, 'closed') in ('closed', 'reindexed'):
        return bag_info(folder)
    topics: dict[str, tuple[str, tuple[Qos, ...], str]] = {
        name: (t.msgtype, t.qos_profiles, '') for name, t in
        (_topics_from_metadata(info).items() if info else [])}
    hashes = {e.get('topic_metadata', {}).get('name'): e.get('topic_metadata', {}).get(
        'type_description_hash', '') for e in ((info or {}).get('topics_with_message_count')
                                               or [])}
    stats: list[_FileStats] = []
    for name in files:
        file_stats = _FileStats(name)
        salvage = name in incomplete
        tmp = folder / f'.{name}.reindex'
        writer = None
        out = None
        try:
            if salvage:
                out = open(tmp, 'wb')
                writer = Writer(out, compression=CompressionType.NONE)
                writer.start(profile='ros2', library=LIBRARY)
            schema_ids: dict[str, int] = {}
            channel_ids: dict[str, int] = {}
            for message, channel in _iter_file(folder / name, None, salvage=salvage):
                file_stats.add(message.topic, message.stamp_ns)
                if message.topic not in topics:
                    try:
                        qos = tuple(parse_qos(channel.metadata.get('offered_qos_profiles', '')))
                    except Exception:  # noqa: BLE001
                        qos = ()
                    topics[message.topic] = (message.msgtype, qos,
                                             channel.metadata.get('topic_type_hash', ''))
                if writer is None:
                    continue
                if message.topic not in channel_ids:
                    if message.msgtype not in schema_ids:
                        text = MessageDefinitions().definition(message.msgtype)[0] \
                            if message.msgtype else ''
                        schema_ids[message.msgtype] = writer.register_schema(
                            name=message.msgtype, encoding='ros2msg' if text else '',
                            data=text.encode())
                    channel_ids[message.topic] = writer.register_channel(
                        topic=message.topic, message_encoding='cdr',
                        schema_id=schema_ids[message.msgtype], metadata=dict(channel.metadata))
                writer.add_message(channel_ids[message.topic], log_time=message.stamp_ns,
                                   data=message.data, publish_time=message.stamp_ns,
                                   sequence=file_stats.count)
            if writer is not None:
                writer.finish()
                out.flush()
                os.fsync(out.fileno())
                out.close()
                out = None
                if file_stats.count:
                    os.replace(tmp, folder / name)
                else:
                    tmp.unlink()
                    (folder / name).unlink()
        finally:
            if out is not None:
                out.close()
            if tmp.exists():
                tmp.unlink()
        if file_stats.count or not salvage:
            stats.append(file_stats)
    merged = {name: (t[0], t[1], t[2] or hashes.get(name, '')) for name, t in topics.items()}
    custom[STATE_KEY] = 'reindexed'
    _dump_metadata(folder, _metadata_dict(stats, merged, custom))
    return bag_info(folder)


def write_messages(path: Path | str, messages: Iterable[BagMessage],
                   qos: dict[str, Sequence[Qos]] | None = None, **writer_options) -> BagInfo:
    """Write a whole bag from messages in one go (tests, tools, bag filters).

    Returns:
        The finished bag's description.
    """
    qos = qos or {}
    with BagWriter(path, **writer_options) as writer:
        for message in messages:
            writer.add_topic(message.topic, message.msgtype, qos.get(message.topic, ()))
            writer.write(message.topic, message.stamp_ns, message.data)
    return bag_info(path)
