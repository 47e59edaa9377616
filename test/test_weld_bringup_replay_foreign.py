"""Bags from elsewhere: a scanCONTROL recording written by rosbags' own writer, and damaged bags.

The bag is what a real cell leaves with ``ros2 bag record -s mcap``: rosbag2
layout, metadata version 9, CDR, the scanCONTROL driver's PointCloud2 (x, y,
z, intensity float32 at 0/4/8/16 in a 32-byte point, y = 0, invalid points
z = +inf keeping x, is_dense true, frame ``scancontrol``), the robot's TCP as
PoseStamped and /clock. It replays through laser_profiler's scan action (the
replayed robot plays its moves) and is read by ``weld measure``; both must
find the groove the profiles were made from.

Damaged bags (cut mid-chunk, garbage bytes, no metadata.yaml, a wrong topic
type) get a clear error from every reader: ``weld bag info``, ``weld bag play``,
``weld measure`` and the replay -- never a hang or a traceback.
"""

import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import REPO_ROOT, child_env
from weld_core.frames import Pose
from weld_core.groove import VGroove
from weld_laser.synthetic import ProfilePlacement, synthesize_profile

GROOVE = VGroove(thickness_mm=10.0, groove_angle_deg=60.0, root_gap_mm=2.0, root_face_mm=1.5,
                 length_mm=400.0)
SEAM = Pose.from_kuka(420.0, -40.0, 0.0, 90.0, 0.0, 0.0)   # seam frame {S} in base
START_Y_MM = 80.0          # the scan covers [80, 200] mm of a 400 mm groove: no ends in view
SCAN_MM = 120.0
SPEED_MM_S = 20.0
STANDOFF_MM = 250.0        # sensor to the top surface
T0_NS = 1_000_000_000_000  # the recording's first stamp: 1000 s


def _hand_laser() -> Pose:
    data = yaml.safe_load((REPO_ROOT / 'config' / 'cell' / 'hand_laser.yaml').read_text())
    return Pose(np.array(data['translation_mm']), np.array(data['rotation_xyzw']))


def _tcp_in_seam() -> Pose:
    """A TCP pose that puts the laser plane across the seam, looking straight down."""
    hand_laser = _hand_laser()
    sensor_rotation = np.column_stack([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    rotation = sensor_rotation @ hand_laser.rotation.T
    sensor_origin = np.array([0.0, 0.0, GROOVE.thickness_mm + STANDOFF_MM])
    position = sensor_origin - rotation @ hand_laser.position_mm
    return Pose.from_matrix(np.block([[rotation, position[:, None]], [np.zeros((1, 3)), 1.0]]))


def _kuka(pose: Pose) -> list[float]:
    return [float(v) for v in pose.to_kuka()]


def _sensor_pose_at(tcp_in_seam: Pose, y_mm: float) -> Pose:
    return Pose(np.array([0.0, y_mm, 0.0])) @ tcp_in_seam @ _hand_laser()


def _motion(tcp_in_seam: Pose):
    """(stamp_ns, sensor y in {S} of the TCP, z lift mm) of the recorded robot: rest, approach,
    rest, the scan leg, rest -- what laser_profiler will ask for (its laser lead included)."""
    from weld_laser.laser_profiler_node import laser_lead_mm

    lead = laser_lead_mm(tcp_in_seam, _hand_laser())
    y0, y1 = START_Y_MM - lead, START_Y_MM + SCAN_MM - lead
    samples, dt = [], 0.02
    t = 0.0

    def hold(y, lift, seconds):
        nonlocal t
        for _ in range(int(seconds / dt)):
            samples.append((t, y, lift))
            t += dt

    def move(y_from, y_to, lift_from, lift_to, seconds):
        nonlocal t
        n = int(seconds / dt)
        for k in range(1, n + 1):
            s = 0.5 - 0.5 * math.cos(math.pi * k / n)      # smooth start and stop
            samples.append((t, y_from + (y_to - y_from) * s, lift_from + (lift_to - lift_from) * s))
            t += dt

    hold(y0, 30.0, 0.6)
    move(y0, y0, 30.0, 0.0, 1.5)           # approach: down onto the scan start
    hold(y0, 0.0, 0.6)
    move(y0, y1, 0.0, 0.0, SCAN_MM / SPEED_MM_S * 1.5)
    hold(y1, 0.0, 1.0)
    return [(T0_NS + int(ts * 1e9), y, lift) for ts, y, lift in samples]


def write_scancontrol_bag(path, points=640):
    """The bag, with rosbags' Writer (MCAP, metadata v9), as a real cell records it."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    Time, Header = T['builtin_interfaces/msg/Time'], T['std_msgs/msg/Header']
    Point, Quaternion = T['geometry_msgs/msg/Point'], T['geometry_msgs/msg/Quaternion']
    rng = np.random.default_rng(9)
    tcp_in_seam = _tcp_in_seam()
    motion = _motion(tcp_in_seam)
    leg_from = min(y for _, y, lift in motion if lift == 0.0)

    def scanning(y, lift):
        return lift == 0.0 and y > leg_from + 1e-6 or lift == 0.0 and y == leg_from

    fields = [T['sensor_msgs/msg/PointField'](name=n, offset=o, datatype=7, count=1)
              for n, o in (('x', 0), ('y', 4), ('z', 8), ('intensity', 16))]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        clock = writer.add_connection('/clock', 'rosgraph_msgs/msg/Clock', typestore=store)
        pose_c = writer.add_connection('/rsi/tcp_pose', 'geometry_msgs/msg/PoseStamped',
                                       typestore=store)
        cloud_c = writer.add_connection('/scancontrol_pointcloud', 'sensor_msgs/msg/PointCloud2',
                                        typestore=store)
        for k, (stamp_ns, y, lift) in enumerate(motion):
            stamp = Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
            writer.write(clock, stamp_ns, store.serialize_cdr(
                T['rosgraph_msgs/msg/Clock'](clock=stamp), 'rosgraph_msgs/msg/Clock'))
            tcp = SEAM @ Pose(np.array([0.0, y, lift])) @ tcp_in_seam
            p, q = tcp.position_mm / 1e3, tcp.quaternion_xyzw
            pose = T['geometry_msgs/msg/PoseStamped'](
                header=Header(stamp=stamp, frame_id='base'),
                pose=T['geometry_msgs/msg/Pose'](position=Point(x=p[0], y=p[1], z=p[2]),
                                                 orientation=Quaternion(x=q[0], y=q[1], z=q[2],
                                                                        w=q[3])))
            writer.write(pose_c, stamp_ns, store.serialize_cdr(pose,
                                                               'geometry_msgs/msg/PoseStamped'))
            if k % 4 or not scanning(y, lift):
                continue   # profiles at 12.5 Hz on the scan leg (the transfer runs for the scan)
            x_mm, z_mm = synthesize_profile(
                GROOVE, ProfilePlacement(seam_x_mm=0.0, standoff_mm=STANDOFF_MM + lift),
                n_points=points, noise_mm=0.02, dropout_bursts=1, rng=rng)
            buffer = np.zeros((points, 8), dtype=np.float32)
            invalid = ~np.isfinite(z_mm)
            buffer[:, 0] = np.where(np.isfinite(x_mm), x_mm / 1e3, np.inf)
            buffer[:, 2] = np.where(invalid, np.inf, z_mm / 1e3)
            buffer[:, 4] = np.where(invalid, 0.0, 800.0)
            cloud = T['sensor_msgs/msg/PointCloud2'](
                header=Header(stamp=stamp, frame_id='scancontrol'), height=1, width=points,
                fields=fields, is_bigendian=False, point_step=32, row_step=32 * points,
                data=np.frombuffer(buffer.tobytes(), dtype=np.uint8), is_dense=True)
            writer.write(cloud_c, stamp_ns + 2_000_000, store.serialize_cdr(
                cloud, 'sensor_msgs/msg/PointCloud2'))
    return path


def _inputs():
    start = SEAM @ Pose(np.array([0.0, START_Y_MM, 0.0]))
    return {'goal': {'joint_sequence': 1, 'seam_frame_kuka': _kuka(start),
                     'scan_length_mm': SCAN_MM, 'speed_mm_s': SPEED_MM_S,
                     'profile_spacing_mm': 1.0, 'single_pass': True},
            'parameters': {'tcp_in_seam': _kuka(_tcp_in_seam())}}


@pytest.fixture(scope='module')
def scancontrol_bag(tmp_path_factory):
    return write_scancontrol_bag(tmp_path_factory.mktemp('foreign') / 'cell_scan')


def _weld(*argv, timeout=240):
    """Run the weld CLI in a child process; (code, stdout, stderr)."""
    done = subprocess.run([sys.executable, '-m', 'weld_bringup.cli', *map(str, argv)],
                          env=child_env(), capture_output=True, text=True, timeout=timeout)
    return done.returncode, done.stdout, done.stderr


def test_the_bag_is_rosbag2_mcap_v9_in_the_driver_layout(scancontrol_bag):
    from weld_bringup.bag import bag_info, read_bag

    meta = yaml.safe_load((scancontrol_bag / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['version'] == 9
    assert meta['rosbag2_bagfile_information']['storage_identifier'] == 'mcap'
    info = bag_info(scancontrol_bag)
    assert {t.name: t.msgtype for t in info.topics}['/scancontrol_pointcloud'] == \
        'sensor_msgs/msg/PointCloud2'
    first = next(read_bag(scancontrol_bag, topics=['/scancontrol_pointcloud']))
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2
    cloud = deserialize_message(first.data, PointCloud2)
    assert [(f.name, f.offset) for f in cloud.fields] == [('x', 0), ('y', 4), ('z', 8),
                                                           ('intensity', 16)]
    assert cloud.point_step == 32 and cloud.is_dense and cloud.header.frame_id == 'scancontrol'


def test_weld_measure_reads_the_groove(scancontrol_bag):
    code, out, err = _weld('measure', scancontrol_bag, '--json')
    assert code == 0, err
    aggregate = json.loads(out)['aggregate']
    assert aggregate['valid_profiles'] >= 0.9 * aggregate['profiles']
    assert aggregate['thickness_mm'] == pytest.approx(GROOVE.thickness_mm, abs=0.1)
    assert aggregate['groove_angle_deg'] == pytest.approx(GROOVE.groove_angle_deg, abs=0.5)
    assert aggregate['root_gap_mm'] == pytest.approx(GROOVE.root_gap_mm, abs=0.1)
    assert aggregate['root_face_mm'] == pytest.approx(GROOVE.root_face_mm, abs=0.1)


@pytest.mark.slow
def test_laser_profiler_scans_the_recorded_groove(scancontrol_bag):
    from weld_bringup.replay import replay_seam_scan

    result = replay_seam_scan(scancontrol_bag, _inputs())
    assert result['success'], result['message']
    assert result['moves'] == 2     # the approach and the scan leg, as recorded
    f = result['features']
    assert f['thickness_mm']['value'] == pytest.approx(GROOVE.thickness_mm, abs=0.1)
    assert f['groove_angle_deg']['value'] == pytest.approx(GROOVE.groove_angle_deg, abs=0.5)
    assert f['root_gap_mm']['value'] == pytest.approx(GROOVE.root_gap_mm, abs=0.1)
    assert f['root_face_mm']['value'] == pytest.approx(GROOVE.root_face_mm, abs=0.1)
    assert f['thickness_mm']['samples'] >= 50    # 112 profiles, thinned to 1 mm
    # the measured seam line lies on the true one ({S} Z = 0, X = 0), in base
    for key in ('start_point_mm', 'end_point_mm'):
        in_seam = SEAM.inverse().transform_points(np.array([f[key]]))[0]
        assert abs(in_seam[0]) < 0.3 and abs(in_seam[2]) < 0.3, (key, in_seam)


# --- damaged bags --------------------------------------------------------------------------------

def _damaged(source, target, how):
    shutil.copytree(source, target)
    (mcap,) = sorted(target.glob('*.mcap'))
    data = bytearray(mcap.read_bytes())
    if how == 'cut':
        mcap.write_bytes(bytes(data[:len(data) // 2]))        # mid-chunk
    elif how == 'garbage':     # 256 random bytes over the head of the second chunk
        from mcap.reader import make_reader
        with open(mcap, 'rb') as stream:
            chunks = make_reader(stream).get_summary().chunk_indexes
        start = sorted(c.chunk_start_offset for c in chunks)[1] + 1
        data[start:start + 256] = np.random.default_rng(1).integers(
            0, 256, 256, dtype=np.uint8).tobytes()
        mcap.write_bytes(bytes(data))
    elif how == 'no-metadata':
        (target / 'metadata.yaml').unlink()
    return target


def _wrong_type_bag(path):
    """A bag whose profile topic carries std_msgs/String and whose TCP topic is a String too."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    String = store.types['std_msgs/msg/String']
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic in ('/scancontrol_pointcloud', '/rsi/tcp_pose'):
            c = writer.add_connection(topic, 'std_msgs/msg/String', typestore=store)
            for k in range(5):
                writer.write(c, T0_NS + k * 10**7, store.serialize_cdr(String(data=f'{k}'),
                                                                        'std_msgs/msg/String'))
    return path


@pytest.fixture(scope='module')
def damaged(scancontrol_bag, tmp_path_factory):
    root = tmp_path_factory.mktemp('damaged')
    bags = {how: _damaged(scancontrol_bag, root / how, how)
            for how in ('cut', 'garbage', 'no-metadata')}
    bags['wrong-type'] = _wrong_type_bag(root / 'wrong-type')
    return bags


def _no_traceback(text):
    assert 'Traceback' not in text, text


@pytest.mark.parametrize('how', ['cut', 'garbage', 'no-metadata', 'wrong-type'])
def test_weld_bag_info_names_the_damage(damaged, how):
    code, out, err = _weld('bag', 'info', damaged[how])
    _no_traceback(err + out)
    if how == 'cut':        # salvaged up to the last whole chunk, and said so
        assert code == 0 and 'truncated' in out, out
    elif how == 'garbage':
        assert code == 1 and 'damaged' in err, err
    elif how == 'no-metadata':
        assert code == 0 and 'no metadata.yaml' in out, out
    else:                   # a foreign type is no damage to a bag
        assert code == 0 and 'std_msgs/msg/String' in out


@pytest.mark.parametrize('how', ['cut', 'garbage', 'no-metadata', 'wrong-type'])
def test_weld_measure_names_the_damage(damaged, how):
    code, out, err = _weld('measure', damaged[how])
    _no_traceback(err + out)
    assert code == 2, (out, err)
    expected = {'cut': 'truncated', 'garbage': 'damaged', 'no-metadata': 'metadata.yaml',
                'wrong-type': 'not PointCloud2'}[how]
    assert expected in err, err


@pytest.mark.slow
@pytest.mark.parametrize('how', ['cut', 'garbage'])
def test_weld_bag_play_names_the_damage(damaged, how):
    code, out, err = _weld('bag', 'play', damaged[how], '--fast')
    _no_traceback(err + out)
    if how == 'cut':         # plays what was salvaged, and says the bag is truncated
        assert code == 0 and 'truncated' in err, (out, err)
    else:
        assert code == 1 and 'damaged' in err, (out, err)


@pytest.mark.parametrize('how', ['cut', 'garbage', 'no-metadata', 'wrong-type'])
def test_the_replay_refuses_a_damaged_bag(damaged, how):
    from weld_bringup.bag import BagError
    from weld_bringup.regress import RegressError
    from weld_bringup.replay import run_replay

    with pytest.raises((BagError, RegressError)) as caught:
        run_replay('seam_scan', damaged[how], _inputs())
    expected = {'cut': 'truncated', 'garbage': 'damaged', 'no-metadata': 'metadata.yaml',
                'wrong-type': 'PoseStamped'}[how]
    assert expected in str(caught.value)
