"""Bags (pure side): rosbag2 layout, metadata version, rosbags compatibility, recovery, errors."""

import os
import shutil
from types import SimpleNamespace

import pytest
import yaml
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import String

from weld_bringup import bag as bag_module
from weld_bringup.bag import (METADATA_VERSION, BagCorruptError, BagError, BagMessage, BagWriter,
                              MessageDefinitions, bag_info, make_qos, playback_qos, read_bag,
                              reindex, write_messages)
from weld_bringup.bag_cli import register  # noqa: F401 - the CLI module must import
from weld_bringup.cli import main as weld_main


def _strings(n, topic='/chatter', t0=1_700_000_000_000_000_000, step=1_000_000):
    return [BagMessage(topic, 'std_msgs/msg/String', t0 + i * step,
                       serialize_message(String(data=f'weld {i}'))) for i in range(n)]


def test_metadata_is_rosbag2_jazzy_version_9(tmp_path):
    from weld_interfaces.msg import JobStatus
    status = JobStatus(state='WELDING', joint_sequence=2)
    messages = _strings(5) + [BagMessage('/job/status', 'weld_interfaces/msg/JobStatus',
                                         1_700_000_000_010_000_000, serialize_message(status))]
    info = write_messages(tmp_path / 'bag', messages,
                          qos={'/job/status': [make_qos(transient_local=True, depth=1)]})
    meta = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    data = meta['rosbag2_bagfile_information']
    # Jazzy's rosbag2_storage BagMetadata::version is 9 (bag_metadata.hpp, jazzy branch).
    assert METADATA_VERSION == 9 and data['version'] == 9
    for key in ('storage_identifier', 'duration', 'starting_time', 'message_count',
                'topics_with_message_count', 'compression_format', 'compression_mode',
                'relative_file_paths', 'files', 'custom_data', 'ros_distro'):
        assert key in data, key
    assert data['storage_identifier'] == 'mcap' and data['message_count'] == 6
    topics = {t['topic_metadata']['name']: t for t in data['topics_with_message_count']}
    status_meta = topics['/job/status']['topic_metadata']
    # v9 QoS: a YAML list of mappings with policy names (not v8's embedded string).
    assert status_meta['offered_qos_profiles'][0]['durability'] == 'transient_local'
    assert status_meta['offered_qos_profiles'][0]['history'] == 'keep_last'
    # The hash of our own interface equals the one rosidl generated for it.
    generated = (MessageDefinitions()._roots[-1] / 'weld_interfaces' / 'msg' / 'JobStatus.json')
    if generated.exists():
        assert status_meta['type_description_hash'] in generated.read_text()
    assert status_meta['type_description_hash'].startswith('RIHS01_')
    assert info.state == 'closed' and info.message_count == 6
    assert [f for f in os.listdir(tmp_path / 'bag') if f.endswith('.mcap')] == ['bag_0.mcap']


def test_rosbags_reads_our_bag_and_deserialises_every_message(tmp_path):
    from weld_interfaces.msg import JobStatus
    status = JobStatus(state='SCANNING', joint_sequence=3, progress=0.25)
    messages = _strings(20) + [BagMessage('/job/status', 'weld_interfaces/msg/JobStatus',
                                          1_700_000_000_050_000_000, serialize_message(status))]
    write_messages(tmp_path / 'bag', messages)
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(tmp_path / 'bag') as reader:
        assert reader.message_count == 21
        # our custom type's definition is in the bag, so rosbags can decode it
        from rosbags.typesys import get_types_from_msg
        for connection in reader.connections:
            if connection.msgtype.startswith('weld_interfaces'):
                typestore.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        texts, jobs = [], []
        for connection, stamp, raw in reader.messages():
            decoded = typestore.deserialize_cdr(raw, connection.msgtype)
            (texts if connection.topic == '/chatter' else jobs).append(decoded)
    assert [t.data for t in texts] == [f'weld {i}' for i in range(20)]
    assert jobs[0].state == 'SCANNING' and jobs[0].joint_sequence == 3
    # and our reader gives back rclpy-deserialisable bytes in time order
    read = list(read_bag(tmp_path / 'bag'))
    assert [m.stamp_ns for m in read] == sorted(m.stamp_ns for m in messages)
    assert deserialize_message(read[0].data, String).data == 'weld 0'


def test_bag_written_by_rosbags_own_writer_is_read(tmp_path):
    typestore = get_typestore(Stores.ROS2_JAZZY)
    path = tmp_path / 'foreign'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection('/chatter', 'std_msgs/msg/String', typestore=typestore)
        for i in range(7):
            msg = typestore.types['std_msgs/msg/String'](data=f'x{i}')
            writer.write(connection, 100 + i, typestore.serialize_cdr(msg, 'std_msgs/msg/String'))
    info = bag_info(path)
    assert info.state == 'closed' and info.message_count == 7
    assert [t.name for t in info.topics] == ['/chatter']
    data = [deserialize_message(m.data, String).data for m in read_bag(path)]
    assert data == [f'x{i}' for i in range(7)]


def test_splits_into_finished_files_that_rosbags_reads_while_recording(tmp_path, monkeypatch):
    # the writer's wall clock, 7 ms per message: files of 9, 8 and 8 messages
    # finished and 5 streaming, whatever the machine's load
    clock_s = [0.0]
    monkeypatch.setattr(bag_module, 'time', SimpleNamespace(monotonic=lambda: clock_s[0]))
    path = tmp_path / 'live'
    writer = BagWriter(path, split_s=0.05, flush_s=0.01)
    writer.open()
    writer.add_topic('/chatter', 'std_msgs/msg/String', [make_qos()])
    for i, message in enumerate(_strings(30)):
        clock_s[0] = 0.007 * i
        writer.write(message.topic, message.stamp_ns, message.data)
    writer.flush()
    # the recorder is still running: what is on disk is already a valid bag
    snapshot = tmp_path / 'snapshot'
    shutil.copytree(path, snapshot)
    with Reader(snapshot) as reader:
        finished = reader.message_count
    info = bag_info(snapshot)
    assert info.state == 'recovered'
    assert info.message_count == 30          # finished files + the streamed unfinished one
    assert finished == 25                    # rosbags sees the finished files only...
    assert reindex(snapshot).message_count == 30
    with Reader(snapshot) as reader:         # ...until reindex makes it whole
        assert reader.message_count == 30
        assert sum(1 for _ in reader.messages()) == 30
    writer.close()
    assert bag_info(path).state == 'closed' and bag_info(path).message_count == 30


def test_torn_last_chunk_loses_only_that_chunk(tmp_path):
    path = tmp_path / 'torn'
    writer = BagWriter(path, split_s=100.0, flush_s=100.0)
    writer.open()
    writer.add_topic('/chatter', 'std_msgs/msg/String')
    for message in _strings(10):
        writer.write(message.topic, message.stamp_ns, message.data)
    writer.flush()
    first_size = (path / 'torn_0.mcap').stat().st_size
    for message in _strings(10, t0=1_800_000_000_000_000_000):
        writer.write(message.topic, message.stamp_ns, message.data)
    writer.flush()
    mcap = path / 'torn_0.mcap'
    size = mcap.stat().st_size
    snapshot = tmp_path / 'snap'
    shutil.copytree(path, snapshot)
    # the kill tore the second chunk (it spans most of what the second flush wrote)
    os.truncate(snapshot / 'torn_0.mcap', (first_size + size) // 2)
    info = bag_info(snapshot)
    assert info.state == 'recovered' and info.message_count == 10
    assert len(list(read_bag(snapshot))) == 10
    writer.close()


@pytest.mark.parametrize('damage', ['garbage_file', 'bad_yaml', 'bad_version', 'missing_file',
                                    'empty_dir', 'no_path', 'zero_bytes'])
def test_corrupt_bags_give_clear_errors(tmp_path, damage, capsys):
    path = tmp_path / 'bag'
    write_messages(path, _strings(3))
    meta = path / 'metadata.yaml'
    expected = BagError
    match = None
    if damage == 'garbage_file':
        (path / 'bag_0.mcap').write_bytes(b'not an mcap at all' * 10)
        expected, match = BagCorruptError, 'not an MCAP file'
    elif damage == 'bad_yaml':
        meta.write_text('rosbag2_bagfile_information: [unclosed')
        expected, match = BagCorruptError, 'metadata.yaml: not valid YAML'
    elif damage == 'bad_version':
        meta.write_text(meta.read_text().replace('version: 9', 'version: 42'))
        expected, match = BagCorruptError, 'metadata version 42'
    elif damage == 'missing_file':
        (path / 'bag_0.mcap').rename(path / 'elsewhere.bin')
        expected, match = BagCorruptError, 'lists bag_0.mcap, which is missing'
    elif damage == 'empty_dir':
        shutil.rmtree(path)
        path.mkdir()
        match = 'holds no .mcap file'
    elif damage == 'no_path':
        path = tmp_path / 'nothing_here'
        match = 'no bag at'
    elif damage == 'zero_bytes':
        (path / 'bag_0.mcap').write_bytes(b'')
        meta.unlink()
        info = bag_info(path)   # an empty unfinished file: an empty, recovered bag
        assert info.message_count == 0 and info.state == 'recovered'
        return
    with pytest.raises(expected, match=match):
        bag_info(path)
    with pytest.raises(expected):
        list(read_bag(path))
    assert weld_main(['bag', 'info', str(path)]) == 1
    err = capsys.readouterr().err
    assert 'weld bag info: error:' in err and 'Traceback' not in err


def test_writer_refuses_existing_folder_and_unknown_topic(tmp_path):
    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagError, match='exists already'):
        BagWriter(tmp_path / 'exists')
    with BagWriter(tmp_path / 'b') as writer:
        with pytest.raises(BagError, match='was not added'):
            writer.write('/nope', 1, b'')
        writer.add_topic('/a', 'std_msgs/msg/String')
        with pytest.raises(BagError, match='already recorded as std_msgs/msg/String'):
            writer.add_topic('/a', 'std_msgs/msg/Int32')


def test_playback_qos_follows_the_recorded_publishers():
    assert playback_qos([]).reliability.name == 'RELIABLE'
    latched = playback_qos([make_qos(transient_local=True, depth=1)])
    assert latched.durability.name == 'TRANSIENT_LOCAL' and latched.depth == 1
    mixed = playback_qos([make_qos(), make_qos(reliable=False)])
    assert mixed.reliability.name == 'BEST_EFFORT' and mixed.durability.name == 'VOLATILE'


def test_info_cli_text_and_json(tmp_path, capsys):
    write_messages(tmp_path / 'bag', _strings(4))
    assert weld_main(['bag', 'info', str(tmp_path / 'bag')]) == 0
    text = capsys.readouterr().out
    assert 'closed cleanly' in text and '/chatter' in text and 'Count: 4' in text
    assert weld_main(['bag', 'info', '--json', str(tmp_path / 'bag')]) == 0
    import json
    data = json.loads(capsys.readouterr().out)
    assert data['message_count'] == 4 and data['metadata_version'] == 9
    assert data['topics'][0]['type'] == 'std_msgs/msg/String'
    assert data['duration_s'] == pytest.approx(3e-3)
