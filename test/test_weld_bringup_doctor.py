"""weld doctor: the pure checks on good and bad calibration files, RSI configs, rates and links."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from weld_bringup import doctor as dr
from weld_bringup.cli import main as weld_main
from weld_bringup.graph import apply_overrides, load_graph
from weld_core.frames import kuka_abc_to_matrix

REPO = Path(__file__).resolve().parents[1]
CELL = REPO / 'config' / 'cell'
SIM_RSI = REPO / 'config' / 'rsi' / 'sim' / 'RSI_EthernetConfig_relative.xml'


def _yaml(path: Path, data) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding='utf-8')
    return path


def _camera(tmp_path, **changes) -> Path:
    data = yaml.safe_load((CELL / 'camera_info.yaml').read_text())
    k = data['camera_matrix']['data']
    for key, value in changes.items():
        if key in ('fx', 'fy', 'cx', 'cy'):
            k[{'fx': 0, 'fy': 4, 'cx': 2, 'cy': 5}[key]] = value
        elif key == 'distortion':
            data['distortion_coefficients']['data'] = value
        else:
            data[key] = value
    return _yaml(tmp_path / 'camera_info.yaml', data)


# --- calibration files ---------------------------------------------------------------

def test_the_cells_files_pass():
    camera = dr.check_camera_info(CELL / 'camera_info.yaml')
    assert camera.status == dr.OK, camera
    assert '2448x2048 px' in camera.detail and 'FOV 54.7 deg' in camera.detail
    for kind in ('hand_eye', 'hand_laser'):
        check = dr.check_transform(CELL / f'{kind}.yaml', kind)
        assert check.status == dr.OK, check
        assert 'proper rotation' in check.detail


@pytest.mark.parametrize('changes, message', [
    ({'fx': 2.365, 'fy': 2.3565}, 'horizontal field of view'),   # metres-ish focal length
    ({'fx': 2365.0, 'fy': 1200.0}, 'fx 2365 and fy 1200 px differ'),
    ({'cx': 5000.0}, 'principal point (5000, 1029) px lies outside'),
    ({'image_width': 0}, 'image size 0x2048 px is implausible'),
    ({'distortion': [-0.07, float('nan'), 0.0, 0.0, 0.0]}, 'distortion holds NaN'),
    ({'distortion': [-1.5, 0.0, 0.0, 0.0, 0.0]}, 'folds back inside the image'),
])
def test_absurd_intrinsics_fail_and_name_the_problem(tmp_path, changes, message):
    check = dr.check_camera_info(_camera(tmp_path, **changes))
    assert check.status == dr.FAIL and message in check.detail, check
    assert check.hint


def test_missing_and_unreadable_files(tmp_path):
    missing = dr.check_camera_info(tmp_path / 'nope.yaml')
    assert missing.status == dr.FAIL and 'missing' in missing.detail
    bad = tmp_path / 'hand_eye.yaml'
    bad.write_text('translation_mm: [1, 2, 3\nrotation_xyzw: [0, 0, 0, 1]\n')
    check = dr.check_transform(bad, 'hand_eye')
    assert check.status == dr.FAIL and 'not valid YAML at line' in check.detail, check
    listed = _yaml(tmp_path / 'list.yaml', [1, 2, 3])
    assert 'not a YAML mapping' in dr.check_camera_info(listed).detail
    no_k = _yaml(tmp_path / 'no_k.yaml', {'image_width': 640, 'image_height': 480})
    assert dr.check_camera_info(no_k).status == dr.FAIL


def _matrix_file(tmp_path, rotation, translation=(-340.0, -29.0, 29.0)):
    matrix = np.eye(4)
    matrix[:3, :3] = rotation
    matrix[:3, 3] = translation
    return _yaml(tmp_path / 'hand_eye.yaml', {'parent': 'tcp', 'child': 'camera',
                                              'matrix': matrix.tolist()})


def test_hand_eye_rotation_must_be_proper(tmp_path):
    good = kuka_abc_to_matrix(-58.3, -89.9, -121.9)
    assert dr.check_transform(_matrix_file(tmp_path, good), 'hand_eye').status == dr.OK
    sheared = good.copy()
    sheared[:, 0] *= 1.05
    check = dr.check_transform(_matrix_file(tmp_path, sheared), 'hand_eye')
    assert check.status == dr.FAIL and 'not orthonormal' in check.detail, check
    reflection = good @ np.diag([1.0, 1.0, -1.0])
    check = dr.check_transform(_matrix_file(tmp_path, reflection), 'hand_eye')
    assert check.status == dr.FAIL and 'det -1.000' in check.detail, check


@pytest.mark.parametrize('changes, message', [
    ({'rotation_xyzw': [0.7, 0.0, 0.7, 0.0]}, 'is not a unit quaternion (norm 0.9899)'),
    ({'kuka_abc_deg': [-58.3, -89.9, -100.0]}, 'rotation_xyzw and kuka_abc_deg disagree'),
    ({'translation_mm': [-0.339965756, -0.029, 0.0287]}, 'metres instead of mm'),
    ({'translation_mm': [-3400.0, 0.0, 0.0]}, '3400.0 mm from the TCP'),
    ({'child': 'scancontrol'}, "child is 'scancontrol', expected 'camera'"),
    ({'translation_mm': [1.0, float('inf'), 0.0]}, 'not finite'),
])
def test_bad_hand_eye_values_fail(tmp_path, changes, message):
    data = yaml.safe_load((CELL / 'hand_eye.yaml').read_text())
    data.update(changes)
    check = dr.check_transform(_yaml(tmp_path / 'hand_eye.yaml', data), 'hand_eye')
    assert check.status == dr.FAIL and message in check.detail, check


def test_hand_laser_without_quaternion_uses_abc(tmp_path):
    data = yaml.safe_load((CELL / 'hand_laser.yaml').read_text())
    del data['rotation_xyzw']
    check = dr.check_transform(_yaml(tmp_path / 'hand_laser.yaml', data), 'hand_laser')
    assert check.status == dr.OK and 'tcp -> scancontrol' in check.detail
    del data['kuka_abc_deg']
    check = dr.check_transform(_yaml(tmp_path / 'hand_laser.yaml', data), 'hand_laser')
    assert check.status == dr.FAIL and 'missing field' in check.detail


# --- RSI configuration ------------------------------------------------------------------

def test_rsi_config_port_must_match(tmp_path):
    assert dr.check_rsi_config(SIM_RSI).status == dr.OK
    assert dr.check_rsi_config(SIM_RSI, bridge_port=-1, controller_port=49152).status == dr.OK
    check = dr.check_rsi_config(SIM_RSI, bridge_port=49200)
    assert check.status == dr.FAIL
    assert 'port mismatch: the controller sends to 49152, rsi_bridge listens on 49200' \
        in check.detail
    assert dr.check_rsi_config(SIM_RSI, bridge_port=0).status == dr.FAIL
    broken = tmp_path / 'RSI_EthernetConfig.xml'
    broken.write_text(SIM_RSI.read_text().replace('</CONFIG>', ''))
    check = dr.check_rsi_config(broken)
    assert check.status == dr.FAIL and 'not well-formed XML' in check.detail
    assert dr.check_rsi_config(tmp_path / 'none.xml').status == dr.FAIL
    holdon = tmp_path / 'holdon.xml'
    holdon.write_text(SIM_RSI.read_text().replace('HOLDON="0"', 'HOLDON="1"'))
    check = dr.check_rsi_config(holdon, mode='relative')
    assert check.status == dr.WARN and 'repeats the last increment' in check.detail


def _graph(tmp_path, text: str):
    path = tmp_path / 'graphs' / 'g.yaml'
    path.parent.mkdir(exist_ok=True)
    path.write_text(text)
    return load_graph(path)


def test_graph_files_and_the_simulated_controllers_port(tmp_path):
    graph = _graph(tmp_path, f"""
nodes:
  - {{name: sim_cell, executable: sim_cell, parameters: {{rsi_config: {SIM_RSI}, pc_port: 49300,
                                                        camera.camera_info_file: {CELL}/camera_info.yaml}}}}
  - {{name: rsi_bridge, executable: rsi_bridge, parameters: {{rsi_config: {SIM_RSI}, port: 49301}}}}
  - {{name: qr_localizer, executable: qr_localizer, parameters: {{hand_eye_file: {CELL}/hand_eye.yaml}}}}
  - {{name: laser_profiler, executable: laser_profiler, parameters: {{hand_laser_file: ''}}}}
""")
    params = dr.described_parameters(graph)
    files = dr.calibration_files(graph, params)
    kinds = sorted((f.kind, f.node) for f in files)
    # the laser uses inline parameters (''); sim_cell's camera reads its camera_info file
    assert kinds == [('camera_info', 'sim_cell'), ('hand_eye', 'qr_localizer'),
                     ('rsi_config', 'rsi_bridge'), ('rsi_config', 'sim_cell')]
    checks = {c.detail.split(':')[0]: c for c in dr.check_calibration_files(files, params, graph)}
    bridge = checks['rsi_bridge.rsi_config']
    assert bridge.status == dr.FAIL
    assert 'sim_cell sends to 49300, rsi_bridge listens on 49301' in bridge.detail
    fixed = apply_overrides(graph, {'rsi_bridge.port': 49300})
    params = dr.described_parameters(fixed)
    checks = dr.check_calibration_files(dr.calibration_files(fixed, params), params, fixed)
    status = {c.detail.split(':')[0]: c.status for c in checks}
    assert status == {'sim_cell.rsi_config': dr.OK, 'rsi_bridge.rsi_config': dr.OK,
                      'qr_localizer.hand_eye_file': dr.OK,
                      'sim_cell.camera.camera_info_file': dr.OK}
    # without the simulated camera, the camera driver's file is checked (in <config>/cell,
    # missing here)
    real = apply_overrides(fixed, skip=['sim_cell'])
    params = dr.described_parameters(real)
    files = dr.calibration_files(real, params)
    assert ('camera_info', 'camera driver') in {(f.kind, f.node) for f in files}
    checks = dr.check_calibration_files(files, params, real)
    status = {c.detail.split(':')[0]: c.status for c in checks}
    assert status['camera driver.camera_info_url'] == dr.FAIL


# --- topic expectations and verdicts ----------------------------------------------------

def test_expected_rates_follow_the_node_parameters():
    graph = load_graph(REPO / 'config' / 'graphs' / 'sim.yaml')
    params = dr.described_parameters(graph)
    expected = {e.topic: e for e in dr.expected_topics(graph, params)}
    assert expected['/rsi/tcp_pose'].rate_hz == pytest.approx(25.0)      # 4 ms x 10
    assert expected['/clock'].rate_hz == pytest.approx(10.0)             # 4 ms x 25
    assert expected['/sim/tcp_pose_true'].rate_hz == pytest.approx(25.0)  # 4 ms x 10
    assert expected['/rsi/welder_io'].rate_hz == pytest.approx(25.0)     # 4 ms x 10
    assert expected['/welder/state'].kind == dr.ON_DEMAND                 # with each I/O
    assert expected['/welder/state'].node == '/welder_io'
    assert expected['/scancontrol_pointcloud'].kind == dr.ON_DEMAND       # transfer off
    assert expected['/camera/image_raw'].kind == dr.ON_DEMAND             # triggered (rate 0)
    assert expected['/camera/camera_info'].kind == dr.ON_DEMAND
    assert expected['/sim/ground_truth'].kind == dr.LATCHED
    assert expected['/sim/deposits'].kind == dr.LATCHED
    assert {e.node for e in expected.values() if e.topic.startswith(('/sim/', '/camera/'))} \
        == {'/sim_cell'}
    # the parameters sim_cell really runs with (its defaults) where the description is silent
    bare = dict(params['sim_cell'])
    bare.pop('pose_every_n_cycles', None)
    bare['camera.rate_hz'] = 5.0
    bare_expected = {e.topic: e for e in dr.expected_topics(graph, {**params, 'sim_cell': bare})}
    assert bare_expected['/sim/tcp_pose_true'].rate_hz == pytest.approx(25.0)   # default 10
    assert bare_expected['/camera/image_raw'].rate_hz == 5.0
    assert 'camera.rate_hz = 5' in bare_expected['/camera/image_raw'].why
    params['sim_cell']['profiler.transfer_on_start'] = True
    params['rsi_bridge']['state_rate_hz'] = 20.0
    expected = {e.topic: e for e in dr.expected_topics(graph, params)}
    assert expected['/scancontrol_pointcloud'].rate_hz == 25.0
    assert expected['/rsi/state'].clock == dr.WALL_CLOCK
    table = dr.parse_rates_table({'rates': {'/scancontrol_pointcloud': 300,
                                            '/extra': {'rate_hz': 5, 'clock': 'wall'},
                                            '/robot_description': 'latched'}})
    expected = {e.topic: e for e in dr.expected_topics(graph, params, table)}
    assert expected['/scancontrol_pointcloud'].rate_hz == 300.0
    assert expected['/extra'].clock == dr.WALL_CLOCK
    assert expected['/robot_description'].kind == dr.LATCHED


@pytest.mark.parametrize('data, message', [
    ({'rate': {}}, 'expected a mapping'),
    ({'rates': {'chatter': 10}}, 'must be absolute'),
    ({'rates': {'/a': -1}}, 'expected a rate in Hz > 0'),
    ({'rates': {'/a': {'rate_hz': 5, 'clok': 'wall'}}}, 'unknown field(s) clok'),
    ({'rates': {'/a': {'rate_hz': 5, 'clock': 'sim'}}}, 'clock must be ros or wall'),
])
def test_bad_rates_tables_are_named(data, message):
    with pytest.raises(dr.DoctorError, match=message.replace('(', r'\(').replace(')', r'\)')):
        dr.parse_rates_table(data, 'r.yaml')


def _obs(publishers=1, messages=0, ros=None, wall=None):
    return dr.TopicObservation('/t', publishers, messages, ros, wall, 3.0)


@pytest.mark.parametrize('expectation, observation, status, text', [
    (dr.TopicExpectation('/t', dr.RATE, 100.0, node='/p'), _obs(0), dr.FAIL, 'no publisher'),
    (dr.TopicExpectation('/t', dr.RATE, 100.0), _obs(1, 0), dr.FAIL,
     'silent: no message in 3.0 s (100 Hz expected)'),
    (dr.TopicExpectation('/t', dr.RATE, 100.0), _obs(1, 36, 12.0, 12.0), dr.FAIL,
     'slow: 12 Hz of 100 expected'),
    (dr.TopicExpectation('/t', dr.RATE, 100.0), _obs(1, 300, 99.0, 40.0), dr.OK, '99 Hz'),
    (dr.TopicExpectation('/t', dr.RATE, 20.0, dr.WALL_CLOCK), _obs(1, 60, 5.0, 20.1), dr.OK,
     '20.1 Hz'),
    (dr.TopicExpectation('/t', dr.RATE, 10.0), _obs(1, 90, 30.0, 30.0), dr.WARN, 'fast: 30'),
    (dr.TopicExpectation('/t', dr.LATCHED), _obs(1, 0), dr.FAIL, 'no latched message'),
    (dr.TopicExpectation('/t', dr.LATCHED), _obs(1, 1), dr.OK, 'latched message received'),
    (dr.TopicExpectation('/t', dr.ON_DEMAND), _obs(1, 0), dr.OK, 'on demand'),
    (dr.TopicExpectation('/t', dr.RATE, 10.0), _obs(1, 1), dr.FAIL, 'slow: 1 message'),
    (dr.TopicExpectation('/t', dr.RATE, 10.0), _obs(1, 3, 1.0, 1.0), dr.FAIL, 'slow: 1 Hz'),
    (dr.TopicExpectation('/t', dr.RATE, 50.0), _obs(1, 600, None, 200.0), dr.FAIL,
     'graph time not advancing: 600 message(s)'),
    (dr.TopicExpectation('/t', dr.RATE, 50.0), _obs(1, 600, math.inf, 200.0), dr.FAIL,
     'graph time not advancing: 600 message(s)'),
])
def test_topic_verdicts(expectation, observation, status, text):
    check = dr.check_topic(expectation, observation)
    assert check.status == status and text in check.detail, check
    assert (check.hint != '') == (status != dr.OK)


def _sample(ipoc, late=0, delay=0, connected=True, active=True, fault=''):
    return dr.RsiSample(ipoc, delay, late, 0, 0, connected, active, fault)


def test_rsi_link_verdicts():
    good = [_sample(1000), _sample(5000)]
    assert dr.check_rsi_link(good, 4.0).status == dr.OK
    assert dr.check_rsi_link([], 3.0).status == dr.FAIL
    lost = dr.check_rsi_link([_sample(1000), _sample(1000, connected=False)], 3.0, port=49152)
    assert lost.status == dr.FAIL and 'not connected' in lost.detail and '49152' in lost.hint
    stuck = dr.check_rsi_link([_sample(1000), _sample(1000)], 3.0)
    assert stuck.status == dr.FAIL and 'IPOC not advancing' in stuck.detail
    growing = dr.check_rsi_link([_sample(1000), _sample(5000, late=50)], 3.0)
    assert growing.status == dr.FAIL and 'late count growing' in growing.detail
    few = dr.check_rsi_link([_sample(1000), _sample(5000, late=2)], 3.0)
    assert few.status == dr.WARN
    assert dr.check_rsi_link([_sample(1), _sample(9, fault='watchdog')], 3.0).status == dr.FAIL


# --- the RSI probe against the bridge's own UDP loop ------------------------------------

def _rsi_server():
    from weld_rsi_bridge.controller import RsiController
    from weld_rsi_bridge.protocol import load_rsi_config
    from weld_rsi_bridge.udp_server import RsiServer

    config = load_rsi_config(SIM_RSI)
    server = RsiServer(config, RsiController(config, 'relative', 0.004), bind_ip='127.0.0.1',
                       port=0, ros_timeout_s=0.0)
    server.start()
    return server


def test_probe_gets_well_formed_answers_from_a_real_rsi_server():
    server = _rsi_server()
    port = server.port
    try:
        check = dr.probe_rsi('127.0.0.1', port, SIM_RSI, count=5, timeout_s=2.0)
        assert check.status == dr.OK, check
        assert '5/5 <Rob> answered with <Sen Type="ImFree">' in check.detail
    finally:
        server.shutdown()
    # nothing listens there any more
    check = dr.probe_rsi('127.0.0.1', port, SIM_RSI, count=2, timeout_s=0.3)
    assert check.status == dr.FAIL and '0/2 answered' in check.detail


# --- the command line ----------------------------------------------------------------

def test_cli_exit_codes_offline(tmp_path, capsys):
    assert weld_main(['doctor', 'no_such_graph', '--offline']) == 2
    assert 'no graph named' in capsys.readouterr().err
    rates = tmp_path / 'rates.yaml'
    rates.write_text('rates: {chatter: 5}\n')
    assert weld_main(['doctor', 'sim', '--offline', '--rates', str(rates)]) == 2
    assert 'must be absolute' in capsys.readouterr().err
    assert weld_main(['doctor', 'sim', '--offline', '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert report['ok'] and report['counts']['fail'] == 0 and report['counts']['ok'] >= 5
    bad = _yaml(tmp_path / 'hand_eye.yaml', {'translation_mm': [0.3, 0.0, 0.0],
                                              'rotation_xyzw': [0, 0, 0, 1]})
    code = weld_main(['doctor', 'cell', '--offline', '-p',
                      f'qr_localizer.hand_eye_file:={bad}', '-p', 'rsi_bridge.port:=49000'])
    out = capsys.readouterr().out
    assert code == 1
    assert 'metres instead of mm' in out and 'port mismatch' in out
    assert '2 problem(s): not ready for a job' in out


def test_cli_probe_when_no_bridge_is_in_the_ros_graph(capsys):
    assert weld_main(['doctor', 'cell', '--offline', '--probe-rsi']) == 2
    assert 'drop --offline' in capsys.readouterr().err
    server = _rsi_server()       # an RSI server outside ROS: the graph shows no bridge
    port = server.port
    try:
        code = weld_main(['doctor', 'cell', '--probe-rsi', '--rsi-port', str(port),
                          '--discovery', '1', '--duration', '0.5', '--json'])
    finally:
        server.shutdown()
    checks = {c['name']: c for c in json.loads(capsys.readouterr().out)['checks']}
    assert code == 1                                     # none of the cell's nodes runs
    assert checks['/rsi_bridge']['status'] == 'fail'
    probe = checks[f'RSI probe 127.0.0.1:{port}']
    assert probe['status'] == 'ok' and '5/5' in probe['detail'], probe
