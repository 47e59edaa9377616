"""Bag replay regression: the committed bags of bags/ replayed into the real nodes.

The pure part (tolerant comparison, motion segments, expected files) runs
fast; the replays start the real node (laser_profiler, qr_localizer,
multipass_planner) on an isolated domain, play the bag into it with its own
/clock and compare the node's answer with bags/<name>.expected.yaml. A
perturbed parameter must make the comparison fail.
"""

import math

import numpy as np
import pytest
import yaml

from weld_bringup.regress import (BAG_NAMES, BAGS_DIR, Comparison, RegressError, bag_path,
                                  compare, expected_path, flatten, load_expected, motion_segments,
                                  tolerance_for, write_expected)

# --- pure ---------------------------------------------------------------------------------------


def test_flatten_names_every_leaf_and_list_length():
    flat = flatten({'a': [1.0, {'b': 2}], 'c': {'d': 'x'}})
    assert flat == {'a.#': 2, 'a.0': 1.0, 'a.1.b': 2, 'c.d': 'x'}


def test_most_specific_tolerance_wins():
    tolerances = {'features.*.value': 0.05, 'features.groove_angle_deg.value': 0.2, '*': 9.0}
    assert tolerance_for('features.groove_angle_deg.value', tolerances) == 0.2
    assert tolerance_for('features.thickness_mm.value', tolerances) == 0.05
    assert tolerance_for('other', tolerances) == 9.0
    assert tolerance_for('other', {}) is None


def test_compare_passes_within_and_fails_beyond_tolerance():
    expected = {'f': {'thickness_mm': {'value': 10.0, 'samples': 100}}, 'ok': True,
                'pts': [1.0, 2.0], 'message': 'a'}
    tolerances = {'f.*.value': 0.05, 'f.*.samples': 3}
    same = compare('x', expected, {'f': {'thickness_mm': {'value': 10.04, 'samples': 98}},
                                   'ok': True, 'pts': [1.0, 2.0], 'message': 'other words'},
                   tolerances)
    assert same.ok, same.report()
    moved = compare('x', expected, {'f': {'thickness_mm': {'value': 10.06, 'samples': 100}},
                                    'ok': False, 'pts': [1.0], 'message': 'a'}, tolerances)
    keys = {d.key for d in moved.differences}
    assert keys == {'f.thickness_mm.value', 'ok', 'pts.#', 'pts.1'}
    assert 'FAIL' in moved.report() and 'f.thickness_mm.value' in moved.report()


def test_compare_reports_new_and_missing_outputs():
    result = compare('x', {'a': 1.0}, {'b': 1.0}, {'*': 10.0})
    assert {(d.key, d.why.split(' ')[0]) for d in result.differences} == {('a', 'missing'),
                                                                          ('b', 'not')}


def _stream(moves_mm, rest_s=1.0, speed_mm_s=20.0, dt=0.02):
    """TCP stamps/positions: at rest, then straight moves to each target with rests between."""
    t, p = [0.0], [np.zeros(3)]
    for target in moves_mm:
        for _ in range(int(rest_s / dt)):
            t.append(t[-1] + dt)
            p.append(p[-1])
        start = p[-1]
        steps = max(1, int(np.linalg.norm(np.subtract(target, start)) / speed_mm_s / dt))
        for k in range(1, steps + 1):
            t.append(t[-1] + dt)
            p.append(start + (np.asarray(target, float) - start) * k / steps)
    for _ in range(int(rest_s / dt)):
        t.append(t[-1] + dt)
        p.append(p[-1])
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
    return np.array(t), np.array(p), q


def test_motion_segments_split_moves_at_rest():
    targets = [[10.0, 0.0, 0.0], [10.0, 50.0, 0.0], [10.0, 0.0, 5.0]]
    t, p, q = _stream(targets)
    segments = motion_segments(t, p, q)
    assert len(segments) == 3
    for segment, target in zip(segments, targets):
        assert np.allclose(segment.end_position_mm, target)
        assert segment.end_s > segment.start_s
    assert all(a.end_s < b.start_s for a, b in zip(segments, segments[1:]))


def test_motion_segments_split_moves_that_meet_without_a_rest():
    # approach down, then straight on along Y, then back: no sample at rest between them
    t, p, q = _stream([[0.0, 0.0, -20.0], [0.0, 100.0, -20.0], [0.0, 0.0, -20.0]], rest_s=0.0)
    t, p = np.concatenate([t, t[-1] + 0.02 * np.arange(1, 11)]), np.vstack([p, np.repeat(
        p[-1:], 10, 0)])
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
    ends = [s.end_position_mm for s in motion_segments(t, p, q)]
    assert np.allclose(ends, [[0.0, 0.0, -20.0], [0.0, 100.0, -20.0], [0.0, 0.0, -20.0]])


def test_motion_segments_see_a_turn_in_place_and_reject_bad_stamps():
    t = np.arange(0, 3.0, 0.02)
    angle = np.clip((t - 1.0) / 1.0, 0.0, 1.0) * math.radians(30)
    q = np.stack([np.zeros_like(t), np.zeros_like(t), np.sin(angle / 2), np.cos(angle / 2)], 1)
    (segment,) = motion_segments(t, np.zeros((len(t), 3)), q)
    assert 0.95 < segment.start_s < 1.05 and 1.95 < segment.end_s < 2.1
    with pytest.raises(RegressError, match='increase'):
        motion_segments([0.0, 0.0, 1.0], np.zeros((3, 3)), np.tile([0, 0, 0, 1.0], (3, 1)))


def test_expected_file_round_trip_and_errors(tmp_path):
    path = tmp_path / 'x.expected.yaml'
    data = {'name': 'x', 'kind': 'job', 'inputs': {}, 'tolerances': {'a': 0.1},
            'expected': {'a': 1.23456789, 'b': float('nan'), 'c': -0.0}}
    write_expected(path, data)
    text = path.read_text()
    assert text.startswith('#') and 'weld regress update' in text
    loaded = load_expected(path)
    assert loaded['expected'] == {'a': 1.2346, 'b': None, 'c': 0.0}
    bad = dict(data, tolerances={'a': -1})
    path.write_text(yaml.safe_dump(bad))
    with pytest.raises(RegressError, match='tolerance'):
        load_expected(path)
    path.write_text(': not yaml: [')
    with pytest.raises(RegressError, match='cannot read'):
        load_expected(path)
    with pytest.raises(RegressError, match='no expected-output file'):
        load_expected(tmp_path / 'missing.expected.yaml')


def test_committed_bags_are_small_and_described():
    total = 0
    for name in BAG_NAMES:
        spec = load_expected(expected_path(name))
        assert spec['name'] == name and spec['tolerances'] and spec['expected']
        folder = bag_path(name)
        assert (folder / 'metadata.yaml').is_file()
        total += sum(p.stat().st_size for p in folder.iterdir())
    assert total < 12 * 2**20, f'bags/ holds {total / 2**20:.1f} MiB'


# --- replays into the real nodes ------------------------------------------------------------------

def _replay(name, parameters=None):
    from weld_bringup.regress_cli import check
    return check(name, BAGS_DIR, parameters)


@pytest.mark.slow
@pytest.mark.parametrize('name', BAG_NAMES)
def test_replay_matches_the_expected_outputs(name):
    comparison, actual = _replay(name)
    assert isinstance(comparison, Comparison)
    assert comparison.ok, comparison.report()
    assert comparison.checked > 10


@pytest.mark.slow
def test_hand_laser_off_by_1_mm_fails_the_seam_scan_comparison(tmp_path):
    """The hand-laser transform 1 mm off across the seam moves the measured seam line."""
    from weld_bringup.regress import REPO_ROOT

    nominal = yaml.safe_load((REPO_ROOT / 'config' / 'cell' / 'hand_laser.yaml').read_text())
    perturbed = dict(nominal)
    # scancontrol x (across the laser line) is along -Y of tcp: shift the mount 1 mm along Y
    perturbed['translation_mm'] = [nominal['translation_mm'][0],
                                   nominal['translation_mm'][1] + 1.0,
                                   nominal['translation_mm'][2]]
    path = tmp_path / 'hand_laser_off.yaml'
    path.write_text(yaml.safe_dump(perturbed))
    comparison, actual = _replay('seam_scan', {'hand_laser_file': str(path)})
    assert actual['success'], actual['message']
    assert not comparison.ok
    moved = {d.key for d in comparison.differences}
    assert moved & {f'features.{end}_point_mm.{i}' for end in ('start', 'end')
                    for i in range(3)}, comparison.report()


@pytest.mark.slow
def test_a_deposition_coefficient_change_fails_the_job_comparison():
    """a_H 1.15 instead of the procedure's 1.03: more metal per pass changes the schedule."""
    comparison, actual = _replay('short_job', {'deposition_coefficient': 1.15})
    assert actual['joints'][0]['success'], actual
    assert not comparison.ok, comparison.report()
    assert any('.schedule.' in d.key for d in comparison.differences)
