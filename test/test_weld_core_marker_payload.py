"""The joint QR payload format shared by the simulator and the localiser."""

import pytest

from weld_core.marker_payload import MarkerPayloadError, format_joint_payload, parse_joint_payload


def test_round_trip_with_and_without_name():
    assert parse_joint_payload(format_joint_payload(3)) == (3, None)
    assert parse_joint_payload(format_joint_payload(12, 'plate_A-1')) == (12, 'plate_A-1')
    assert parse_joint_payload(' 7 ') == (7, None)


@pytest.mark.parametrize('text', ['', 'weldjoint:', 'weldjoint:0', 'joint:1', 'weldjoint:1:a b',
                                  'weldjoint:1:' + 'x' * 33, '-2'])
def test_bad_payloads_are_refused(text):
    with pytest.raises(MarkerPayloadError):
        parse_joint_payload(text)


def test_bad_inputs_to_format_are_refused():
    for args in ((0,), (True,), (1, 'bad name')):
        with pytest.raises(MarkerPayloadError):
            format_joint_payload(*args)
