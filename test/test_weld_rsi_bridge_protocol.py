"""RSI protocol, trajectory and safety: the pure modules of weld_rsi_bridge."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from weld_core.frames import kuka_abc_to_matrix, rotation_angle_deg
from weld_rsi_bridge.errors import MalformedDatagram, MoveRejected, RsiConfigError
from weld_rsi_bridge.protocol import (apply_correction, correction_between, load_rsi_config,
                                      parse_datagram, parse_rsi_config, rob_format, sen_format)
from weld_rsi_bridge.safety import SafetyLimits, check_move, step_violation
from weld_rsi_bridge.trajectory import LinearMove, SpeedProfile, WeaveSpec, weave_shape

from conftest import REPO_ROOT

CONFIGS = sorted((REPO_ROOT / 'config' / 'rsi').rglob('RSI_EthernetConfig_*.xml'))

MINIMAL = '''<ROOT><CONFIG><IP_NUMBER>10.0.0.2</IP_NUMBER><PORT>{port}</PORT>
<SENTYPE>{sentype}</SENTYPE><ONLYSEND>FALSE</ONLYSEND></CONFIG>
<SEND><ELEMENTS><ELEMENT TAG="DEF_RIst" TYPE="DOUBLE" INDX="INTERNAL" />{send}</ELEMENTS></SEND>
<RECEIVE><ELEMENTS>{receive}</ELEMENTS></RECEIVE></ROOT>'''
RKORR = ''.join(f'<ELEMENT TAG="RKorr.{a}" TYPE="DOUBLE" INDX="{i + 1}" HOLDON="1" />'
                for i, a in enumerate('XYZABC'))


def test_shipped_configs_parse():
    assert len(CONFIGS) == 4
    for path in CONFIGS:
        config = load_rsi_config(path)
        assert config.port == 49152 and config.sentype == 'ImFree' and not config.onlysend
        holdon = config.receive_holdon()
        # Absolute mode must hold the last offset on a late cycle; relative must not repeat it.
        assert holdon['RKorr.X'] is ('absolute' in path.name)


def test_sen_datagram_exact_bytes():
    config = parse_rsi_config(MINIMAL.format(port=49152, sentype='ImFree', send='',
                                             receive=RKORR + '<ELEMENT TAG="DiO" TYPE="LONG" INDX="7" />'))
    fmt = sen_format(config)
    data = fmt.format((0.0, 1.5, -2.25, 0.1234567, 0.0, -0.000001, 5), 435413237)
    assert data == (b'<Sen Type="ImFree"><RKorr X="0.000000" Y="1.500000" Z="-2.250000" '
                    b'A="0.123457" B="0.000000" C="-0.000001"/><DiO>5</DiO>'
                    b'<IPOC>435413237</IPOC></Sen>')
    assert b'" />' not in data
    parsed = parse_datagram(data, 'Sen')
    assert parsed.ipoc == 435413237 and parsed.type == 'ImFree'
    assert parsed.values['RKorr.Z'] == -2.25 and parsed.values['DiO'] == 5.0


def test_rob_datagram_layout_follows_send_section():
    send = ('<ELEMENT TAG="DEF_Delay" TYPE="LONG" INDX="INTERNAL" />'
            '<ELEMENT TAG="Digout.o1" TYPE="BOOL" INDX="1" />'
            '<ELEMENT TAG="Digout.o2" TYPE="BOOL" INDX="2" />')
    config = parse_rsi_config(MINIMAL.format(port=6008, sentype='X', send=send, receive=RKORR))
    fmt = rob_format(config)
    assert fmt.keys[-3:] == ('Delay.D', 'Digout.o1', 'Digout.o2')
    data = fmt.format((1, 2, 3, 4, 5, 6, 7, 1, 0), 12)
    assert data == (b'<Rob Type="KUKA"><RIst X="1.000000" Y="2.000000" Z="3.000000" A="4.000000" '
                    b'B="5.000000" C="6.000000"/><Delay D="7"/><Digout o1="1" o2="0"/>'
                    b'<IPOC>12</IPOC></Rob>')


@pytest.mark.parametrize('text, field', [
    ('<ROOT><CONFIG>', 'well-formed'),
    (MINIMAL.format(port=70000, sentype='A', send='', receive=RKORR), 'PORT'),
    (MINIMAL.format(port=1, sentype='A"', send='', receive=RKORR), 'SENTYPE'),
    (MINIMAL.format(port=1, sentype='A', send='<ELEMENT TAG="DEF_Nope" TYPE="DOUBLE" INDX="INTERNAL" />',
                    receive=RKORR), 'DEF_Nope'),
    (MINIMAL.format(port=1, sentype='A', send='', receive=RKORR.replace('DOUBLE', 'FLOAT', 1)), 'TYPE'),
    (MINIMAL.format(port=1, sentype='A', send='', receive=RKORR + RKORR), 'twice'),
    (MINIMAL.format(port=1, sentype='A', send='', receive=RKORR.replace('HOLDON="1"', 'HOLDON="2"', 1)),
     'HOLDON'),
    ('<ROOT><CONFIG><PORT>1</PORT></CONFIG></ROOT>', 'missing CONFIG/'),
])
def test_bad_config_names_the_field(text, field):
    with pytest.raises(RsiConfigError, match=field):
        parse_rsi_config(text)


def test_unreadable_config_file(tmp_path):
    with pytest.raises(RsiConfigError, match='cannot read'):
        load_rsi_config(tmp_path / 'missing.xml')


@pytest.mark.parametrize('data', [
    b'',
    b'<Rob Type="KUKA"><RIst X="1" Y="2"',                          # truncated
    b'<Rob Type="KUKA"><RIst X="1"/><IPOC>12</IPOC>',               # no closing root
    b'<Rob Type="KUKA"><RIst X="1"/></Rob>',                       # no IPOC
    b'<Rob Type="KUKA"><IPOC>1.5</IPOC></Rob>',                    # IPOC not an integer
    b'<Rob Type="KUKA"><RIst X="1"/>junk<IPOC>1</IPOC></Rob>',     # text between elements
    b'<Rob Type="KUKA"><RIst X="1"><IPOC>1</IPOC></Rob>',          # unclosed element
    b'\xff\xfe<Rob/>',
    b'<Sen Type="ImFree"><IPOC>1</IPOC></Sen>' * 400,              # too long
])
def test_malformed_datagrams_raise(data):
    with pytest.raises(MalformedDatagram):
        parse_datagram(data, 'Rob')


def test_datagram_numbers_reject_non_finite():
    parsed = parse_datagram(b'<Rob Type="KUKA"><RIst X="nan" Y="1" Z="1" A="0" B="0" C="0"/>'
                            b'<IPOC>4</IPOC></Rob>')
    with pytest.raises(MalformedDatagram, match='RIst.X'):
        parsed.numbers('RIst', ('X', 'Y', 'Z', 'A', 'B', 'C'))


frames = st.tuples(*[st.floats(-500, 500)] * 3, st.floats(-179, 179), st.floats(-89, 89),
                   st.floats(-179, 179))


@settings(max_examples=60, deadline=None)
@given(frames, frames)
def test_correction_between_and_apply_round_trip(a, b):
    ra, pa = kuka_abc_to_matrix(*a[3:]), np.array(a[:3])
    rb, pb = kuka_abc_to_matrix(*b[3:]), np.array(b[:3])
    correction = correction_between(ra, pa, rb, pb)
    r, p = apply_correction(ra, pa, correction)
    assert np.allclose(p, pb, atol=1e-9)
    assert np.allclose(r, rb, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(1, 500), st.floats(1, 300), st.floats(10, 3000))
def test_speed_profile_reaches_length_within_limits(length, speed, accel):
    profile = SpeedProfile(length, speed, accel)
    t = np.linspace(0, profile.duration_s, 2001)
    s, v = profile.sample(t)
    assert s[-1] == pytest.approx(length, abs=1e-9)
    assert np.all(np.diff(s) >= -1e-9)
    assert v.max() <= speed + 1e-9
    # The speed is the derivative of the distance.
    assert np.allclose(np.gradient(s, t)[5:-5], v[5:-5], atol=accel * (t[1] - t[0]) * 2)


def test_linear_move_ends_exactly_and_cancel_decelerates():
    r0, r1 = kuka_abc_to_matrix(0, 90, 0), kuka_abc_to_matrix(10, 80, 5)
    move = LinearMove(r0, np.array([0.0, 0, 0]), r1, np.array([100.0, 0, 0]), 50.0, 500.0, 0.004)
    poses = [move.step() for _ in range(10000) if not move.done]
    rotation, position, _ = poses[-1]
    assert np.allclose(position, [100, 0, 0]) and np.allclose(rotation, r1, atol=1e-12)
    # Orientation follows the same normalised profile: halfway in distance, halfway in angle.
    half = min(poses, key=lambda q: abs(q[1][0] - 50.0))
    assert rotation_angle_deg(r0.T @ half[0]) == pytest.approx(
        rotation_angle_deg(r0.T @ r1) / 2, abs=0.05)

    move = LinearMove(r0, np.zeros(3), r0, np.array([200.0, 0, 0]), 50.0, 500.0, 0.004)
    for _ in range(500):                                     # 2 s: cruising at 50 mm/s
        move.step()
    x_at_cancel = move.step()[1][0]
    move.cancel()
    xs = [move.step()[1][0] for _ in range(1000) if not move.done]
    assert xs[-1] - x_at_cancel == pytest.approx(50.0 ** 2 / (2 * 500.0), abs=0.1)
    assert xs[-1] < 200.0 and move.done


def test_weave_shapes():
    phase = np.linspace(0, 1, 401)
    for pattern in ('sine', 'triangle', 'trapezoid'):
        shape = weave_shape(pattern, phase)
        assert shape.max() == pytest.approx(1.0, abs=1e-3) and shape.min() == pytest.approx(-1.0, abs=1e-3)
    assert np.mean(np.abs(weave_shape('trapezoid', phase)) > 0.999) == pytest.approx(1 / 3, abs=0.02)
    with pytest.raises(MoveRejected, match='pattern'):
        weave_shape('zigzag', phase)


def test_weave_axis_is_lateral_and_required_for_vertical_travel():
    r = kuka_abc_to_matrix(0, 90, 0)
    move = LinearMove(r, np.zeros(3), r, np.array([0.0, 100.0, 0]), 10.0, 100.0, 0.004,
                      weave=WeaveSpec(3.0, 1.0, 'sine', axis=(1.0, 1.0, 0.0)))
    offsets = np.array([move.step()[2] for _ in range(3000) if not move.done])
    assert np.allclose(offsets[:, 1:], 0.0)                   # only across the travel (X)
    with pytest.raises(MoveRejected, match='vertical'):
        LinearMove(r, np.zeros(3), r, np.array([0.0, 0, 50.0]), 10.0, 100.0, 0.004,
                   weave=WeaveSpec(3.0, 1.0))


def test_check_move_and_step_limits():
    limits = SafetyLimits(max_speed_mm_s=100.0, max_step_translation_mm=0.5)
    r = np.eye(3)
    fast = LinearMove(r, np.zeros(3), r, np.array([100.0, 0, 0]), 150.0, 500.0, 0.004)
    with pytest.raises(MoveRejected, match='speed'):
        check_move(limits, fast)
    outside = LinearMove(r, np.zeros(3), r, np.array([0.0, 0, 800.0]), 10.0, 500.0, 0.004)
    with pytest.raises(MoveRejected, match='workspace'):
        check_move(limits, outside)
    check_move(limits, LinearMove(r, np.zeros(3), r, np.array([100.0, 0, 0]), 50.0, 500.0, 0.004))
    assert step_violation(limits, r, np.zeros(3), r, np.array([0.6, 0, 0])) is not None
    assert step_violation(limits, r, np.zeros(3), r, np.array([0.4, 0, 0])) is None
    assert 'rotation' in step_violation(limits, r, np.zeros(3), kuka_abc_to_matrix(1, 0, 0),
                                        np.zeros(3))


@settings(max_examples=100, deadline=None)
@given(st.floats(-180, 180), st.floats(-90, 90), st.floats(-180, 180))
def test_weld_core_kuka_abc_to_quaternion_matches_the_matrix(a, b, c):
    from weld_core.frames import kuka_abc_to_quaternion, matrix_to_quaternion
    q = np.array(kuka_abc_to_quaternion(a, b, c))
    expected = matrix_to_quaternion(kuka_abc_to_matrix(a, b, c))
    assert q[3] >= 0 and np.isclose(np.linalg.norm(q), 1.0)
    assert np.allclose(q, expected, atol=1e-9) or np.allclose(q, -expected, atol=1e-9)
