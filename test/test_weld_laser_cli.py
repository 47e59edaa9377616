"""``weld measure``: .npz and rosbag2 MCAP input, text and JSON output, user errors."""
import argparse
import json

import numpy as np
import pytest

from weld_core.groove import VGroove
from weld_laser.cli import register
from weld_laser.synthetic import ProfilePlacement, synthesize_profile

GROOVE = VGroove(12.0, 80.0, 1.8, 1.5)


def _run(argv, capsys):
    parser = argparse.ArgumentParser(prog='weld')
    register(parser.add_subparsers(dest='command', required=True))
    args = parser.parse_args(argv)
    code = args.func(args)
    out, err = capsys.readouterr()
    return code, out, err


def _profiles(m=6):
    rng = np.random.default_rng(4)
    rows = [np.column_stack(synthesize_profile(GROOVE, ProfilePlacement(seam_x_mm=1.0),
                                               noise_mm=0.02, dropout_bursts=2, rng=rng))
            for _ in range(m)]
    rows.append(np.full_like(rows[0], np.inf))          # an all-invalid profile
    return np.array(rows)


def test_npz_json_has_profiles_and_aggregate(tmp_path, capsys):
    path = tmp_path / 'profiles.npz'
    np.savez(path, points=_profiles())
    code, out, _ = _run(['measure', str(path), '--json'], capsys)
    assert code == 0
    data = json.loads(out)
    assert len(data['profiles']) == 7
    keys = {'thickness_mm', 'groove_angle_deg', 'root_gap_mm', 'root_face_mm', 'seam_x_mm',
            'seam_z_mm', 'confidence'}
    for record in data['profiles'] + [data['aggregate']]:
        assert keys <= set(record)
    last = data['profiles'][-1]
    assert all(last[k] is None for k in keys) and not last['valid']
    agg = data['aggregate']
    assert agg['thickness_mm'] == pytest.approx(12.0, abs=0.1)
    assert agg['groove_angle_deg'] == pytest.approx(80.0, abs=0.2)
    assert agg['root_gap_mm'] == pytest.approx(1.8, abs=0.1)
    assert agg['root_face_mm'] == pytest.approx(1.5, abs=0.1)
    assert agg['seam_x_mm'] == pytest.approx(1.0, abs=0.1)
    assert agg['valid_profiles'] == 6


def test_npz_text_output(tmp_path, capsys):
    path = tmp_path / 'p.npz'
    np.savez(path, points=_profiles(2))
    code, out, _ = _run(['measure', str(path)], capsys)
    assert code == 0
    assert 'aggregate of 2/3 profiles' in out and 'valid points' in out


def _write_bag(path, profiles, topic='/scancontrol_pointcloud'):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    PointCloud2 = store.types['sensor_msgs/msg/PointCloud2']
    PointField = store.types['sensor_msgs/msg/PointField']
    Header = store.types['std_msgs/msg/Header']
    Time = store.types['builtin_interfaces/msg/Time']
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(topic, PointCloud2.__msgtype__, typestore=store)
        for i, p in enumerate(profiles):
            # the driver's layout: float32 x, y, z, intensity in 32-byte points, metres, +inf
            buf = np.zeros((p.shape[0], 8), dtype=np.float32)
            bad = ~np.all(np.isfinite(p), axis=1)
            buf[:, 0] = np.where(bad, np.inf, p[:, 0] / 1000.0)
            buf[:, 2] = np.where(bad, np.inf, p[:, 1] / 1000.0)
            fields = [PointField(name=n, offset=o, datatype=7, count=1)
                      for n, o in (('x', 0), ('y', 4), ('z', 8), ('intensity', 16))]
            msg = PointCloud2(header=Header(stamp=Time(sec=10 + i, nanosec=0),
                                            frame_id='scancontrol'),
                              height=1, width=p.shape[0], fields=fields, is_bigendian=False,
                              point_step=32, row_step=32 * p.shape[0],
                              data=np.frombuffer(buf.tobytes(), dtype=np.uint8),
                              is_dense=False)
            writer.write(conn, (10 + i) * 1_000_000_000,
                         store.serialize_cdr(msg, PointCloud2.__msgtype__))


def test_bag_input_matches_the_npz_result(tmp_path, capsys):
    profiles = _profiles(4)
    bag = tmp_path / 'scan_bag'
    _write_bag(bag, profiles)
    code, out, _ = _run(['measure', str(bag), '--json'], capsys)
    assert code == 0, out
    from_bag = json.loads(out)
    np.savez(tmp_path / 'p.npz', points=profiles)
    _, out, _ = _run(['measure', str(tmp_path / 'p.npz'), '--json'], capsys)
    from_npz = json.loads(out)
    assert len(from_bag['profiles']) == 5
    assert from_bag['profiles'][0]['stamp_s'] == pytest.approx(10.0)
    # float32 metres on the wire: equal to well below a micrometre
    for key in ('thickness_mm', 'groove_angle_deg', 'root_gap_mm', 'seam_x_mm'):
        assert from_bag['aggregate'][key] == pytest.approx(from_npz['aggregate'][key], abs=2e-3)
    # the .mcap file itself is accepted too
    mcap = next(bag.glob('*.mcap'))
    code, _, _ = _run(['measure', str(mcap)], capsys)
    assert code == 0


def test_user_errors_are_one_line_with_exit_code_2(tmp_path, capsys):
    code, _, err = _run(['measure', str(tmp_path / 'missing.npz')], capsys)
    assert code == 2 and 'no such file' in err and 'Traceback' not in err
    bad = tmp_path / 'bad.npz'
    np.savez(bad, points=np.zeros((3, 4)))
    code, _, err = _run(['measure', str(bad)], capsys)
    assert code == 2 and '(M, N, 2)' in err
    other = tmp_path / 'other.npz'
    np.savez(other, profile=np.zeros((1, 4, 2)))
    code, _, err = _run(['measure', str(other)], capsys)
    assert code == 2 and 'no array "points"' in err
    bag = tmp_path / 'bag'
    _write_bag(bag, _profiles(1), topic='/other')
    code, _, err = _run(['measure', str(bag)], capsys)
    assert code == 2 and "no topic '/scancontrol_pointcloud'" in err and '/other' in err
    text = tmp_path / 'notes.txt'
    text.write_text('x')
    code, _, err = _run(['measure', str(text)], capsys)
    assert code == 2 and 'not an .npz' in err
