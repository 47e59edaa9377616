"""``weld plan``: table, JSON fields, files, and clear errors without tracebacks."""

import argparse
import json
from pathlib import Path

import pytest
import yaml

from weld_scheduler.cli import register

REPO = Path(__file__).resolve().parents[1]
JOINT_1 = REPO / 'config' / 'grooves' / 'paper_joint_1.yaml'
WPS = REPO / 'config' / 'wps' / 'paper_table_3_8.yaml'
PASS_KEYS = {'layer', 'pass', 'wire_feed_mm_s', 'travel_speed_mm_s', 'offset_mm', 'height_mm',
             'work_angle_deg', 'weave_width_mm', 'consumable_g', 'arc_time_s'}


def run(argv):
    parser = argparse.ArgumentParser(prog='weld')
    register(parser.add_subparsers(dest='command', required=True))
    args = parser.parse_args(['plan', *map(str, argv)])
    return args.func(args)


def test_json_has_the_pass_fields(capsys):
    assert run([JOINT_1, '--wps', WPS, '--json']) == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data['passes']) == data['total_passes'] > 0
    for row in data['passes']:
        assert PASS_KEYS <= set(row)
    assert [row['pass'] for row in data['passes']] == list(range(1, len(data['passes']) + 1))


def test_table_and_files(tmp_path, capsys):
    out = tmp_path / 'plan'
    assert run([JOINT_1, '--wps', WPS, '--out', out]) == 0
    text = capsys.readouterr().out
    for header in ('pass', 'layer', 'in layer', 'wire feed', 'travel', 'offset', 'height',
                   'work angle', 'weave', 'consumable', 'arc time'):
        assert header in text
    csv_lines = (out / 'schedule.csv').read_text().splitlines()
    saved = yaml.safe_load((out / 'schedule.yaml').read_text())
    assert len(csv_lines) == 1 + len(saved['passes'])
    assert (out / 'schedule.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert not list(out.glob('.*'))        # no temporary files left behind


def test_weights_change_the_json_cost(capsys):
    assert run([JOINT_1, '--wps', WPS, '--json', '--weights', '0,0,1']) == 0
    data = json.loads(capsys.readouterr().out)
    assert data['weights'] == {'passes': 0.0, 'consumable': 0.0, 'time': 1.0}
    assert data['cost']['passes'] == 0.0


@pytest.mark.parametrize('make, extra, match, code', [
    (lambda p: p.write_text('thickness_mm: 15\ngroove_angle_deg: 87\nroot_gap_mm: 2\n'
                            'root_face_mm: 1.8\n'), [], 'missing length_mm', 2),
    (lambda p: p.write_text(JOINT_1.read_text()), ['--weights', '0.5,0.2,0.2'], 'sum to', 2),
    (lambda p: p.write_text('thickness_mm: 40\ngroove_angle_deg: 60\nroot_gap_mm: 2\n'
                            'root_face_mm: 1.8\nlength_mm: 300\n'), [], 'thickness_mm', 3),
    (lambda p: p.write_text('thickness_mm: abc\n'), [], 'missing', 2),
])
def test_user_errors_are_clear(tmp_path, capsys, make, extra, match, code):
    groove = tmp_path / 'groove.yaml'
    make(groove)
    out = tmp_path / 'out'
    assert run([groove, '--wps', WPS, '--out', out, *extra]) == code
    err = capsys.readouterr().err
    assert match in err and 'Traceback' not in err
    assert not out.exists()              # nothing written for a refused plan


def test_empty_procedure_is_refused(tmp_path, capsys):
    wps = tmp_path / 'empty.yaml'
    wps.write_text('')
    assert run([JOINT_1, '--wps', wps]) == 2
    assert 'empty procedure' in capsys.readouterr().err


def test_missing_groove_file(tmp_path, capsys):
    assert run([tmp_path / 'none.yaml', '--wps', WPS]) == 2
    assert 'cannot read groove file' in capsys.readouterr().err
