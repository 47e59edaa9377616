"""Welding procedure files: the paper's Table 3.8, validation and limit checks."""

import copy
from pathlib import Path

import pytest
import yaml

from weld_core.groove import VGroove
from weld_scheduler.errors import GrooveOutOfRangeError, ProcedureError, ProcedureLimitError
from weld_scheduler.wps import (check_groove, check_pass_parameters, heat_input_kj_mm,
                                load_procedure, procedure_from_dict, resolve_procedure_path)

REPO = Path(__file__).resolve().parents[1]
PAPER_WPS = REPO / 'config' / 'wps' / 'paper_table_3_8.yaml'


@pytest.fixture(scope='module')
def paper_data():
    return yaml.safe_load(PAPER_WPS.read_text())


def test_paper_procedure_holds_table_3_8(paper_data):
    procedure = load_procedure(PAPER_WPS)
    sets = {s.name: s for s in procedure.parameter_sets}
    assert sorted(sets) == ['Wc1', 'Wc2', 'Wc3', 'Wc4']
    assert (sets['Wc1'].travel_speed_mm_s, sets['Wc1'].wire_feed_mm_s,
            sets['Wc1'].current_a, sets['Wc1'].voltage_v) == (5.0, 76.63, 144.0, 21.9)
    assert (sets['Wc4'].travel_speed_mm_s, sets['Wc4'].wire_feed_mm_s) == (5.5, 68.3)
    root, second = procedure.fixed_passes
    assert (root.wire_feed_mm_s, root.travel_speed_mm_s) == (41.66, 2.0)
    assert (second.wire_feed_mm_s, second.travel_speed_mm_s) == (75.0, 5.0)
    assert procedure.weaving_factor_mm == 2.0 and procedure.reinforcement_mm == 1.0
    assert procedure.bead_model.deposition_coefficient == 1.03


def test_heat_input_formula():
    # 0.8 * 21.9 V * 144 A / 5 mm/s = 504.6 J/mm
    assert heat_input_kj_mm(144.0, 21.9, 5.0, 0.8) == pytest.approx(0.504576)


def test_pass_outside_limits_is_refused_with_reason():
    procedure = load_procedure(PAPER_WPS)
    with pytest.raises(ProcedureLimitError, match='heat_input_kj_mm'):
        check_pass_parameters('pass 9', 76.63, 1.6, 144.0, 21.9, procedure)
    with pytest.raises(ProcedureLimitError, match='current_a'):
        check_pass_parameters('pass 9', 76.63, 5.0, 260.0, 21.9, procedure)


def test_groove_outside_range_names_the_feature():
    procedure = load_procedure(PAPER_WPS)
    check_groove(VGroove(15.28, 87.6, 2.09, 1.8, 300), procedure)
    with pytest.raises(GrooveOutOfRangeError, match='thickness_mm=30'):
        check_groove(VGroove(30.0, 87.6, 2.09, 1.8, 300), procedure)
    with pytest.raises(GrooveOutOfRangeError, match='groove_angle_deg'):
        check_groove(VGroove(15.0, 140.0, 2.0, 1.8, 300), procedure)


@pytest.mark.parametrize('data', [None, {}, [], 'text'])
def test_empty_procedure_is_refused(data):
    with pytest.raises(ProcedureError, match='empty procedure|parameter_sets'):
        procedure_from_dict(data, 'empty.yaml')


def test_empty_file_is_refused(tmp_path):
    path = tmp_path / 'empty.yaml'
    path.write_text('')
    with pytest.raises(ProcedureError, match='empty procedure'):
        load_procedure(path)


@pytest.mark.parametrize('mutate, match', [
    (lambda d: d.update(parameter_sets=[]), 'parameter_sets'),
    (lambda d: d['parameter_sets'][0].pop('current_a'), "missing key 'current_a'"),
    (lambda d: d['limits'].pop('heat_input_kj_mm'), 'heat_input_kj_mm'),
    (lambda d: d['limits'].update(current_a=[200, 100]), 'min <= max'),
    (lambda d: d['parameter_sets'][1].update(name='Wc1'), 'duplicate'),
    (lambda d: d['parameter_sets'][0].update(current_a=400.0), 'current_a'),
    (lambda d: d['bead_model'].update(typo=1.0), 'unknown bead_model'),
    (lambda d: d['process'].update(arc_efficiency=1.5), 'arc_efficiency'),
])
def test_invalid_procedure_names_the_field(paper_data, mutate, match):
    data = copy.deepcopy(paper_data)
    mutate(data)
    with pytest.raises(ProcedureError, match=match):
        procedure_from_dict(data, 'bad.yaml')


def test_missing_and_bad_files(tmp_path):
    with pytest.raises(ProcedureError, match='cannot read'):
        load_procedure(tmp_path / 'nope.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('limits: [unclosed')
    with pytest.raises(ProcedureError, match='not valid YAML'):
        load_procedure(bad)


def test_relative_path_resolves_against_the_repository(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert resolve_procedure_path('config/wps/paper_table_3_8.yaml') == PAPER_WPS
    with pytest.raises(ProcedureError, match='not found'):
        resolve_procedure_path('config/wps/none.yaml')
