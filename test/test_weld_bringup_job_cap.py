"""A paper joint welded to its cap through the whole graph, on the simulated cell.

The reference paper's joint 1 (config/scenes/paper_joint_1.yaml: the main
job's first joint alone, 14 passes in the paper) from localisation to its last
cap pass, every node in its own process over the real RSI UDP link in fast
mode. The cap passes start above the beads of all the layers below: a deposit
that depends on the machine's load (metal piling up at the pass starts while
the torch rests with the arc on) shows here as an arc refused with the wire
inside the work.
"""

import json

import pytest

from conftest import run_demo_job

pytestmark = [pytest.mark.slow, pytest.mark.timeout(3600)]


@pytest.fixture(scope='module')
def cap_job(tmp_path_factory):
    return run_demo_job(tmp_path_factory.mktemp('runs'), 'paper_joint_1.yaml',
                        (('sequencer.capture_poses', [331.0, 119.0, 10.0, 0.0, 89.0, 0.0]),),
                        3000.0)


def test_paper_joint_welded_to_its_cap(cap_job):
    code, run_dir, lines = cap_job
    summary = json.loads((run_dir / 'summary.json').read_text())
    assert code == 0 and summary['state'] == 'DONE', '\n'.join(lines[-40:])
    (joint,) = summary['joints']
    assert joint['success'], joint['message']
    # the paper welded this joint in 14 passes; the planner's cost function may
    # trade a pass for a parameter set, but not by much
    assert joint['passes_completed'] == joint['passes_planned']
    assert 12 <= joint['passes_completed'] <= 16
    assert not summary['errors'], summary['errors']
    fill = joint['fill']
    assert fill['fill_fraction_welded'] >= 1.0
    # excess weld metal within ISO 5817 level C (1 mm + 0.15 b, at most 5 mm)
    assert 0.0 <= fill['fill_height_mm'] - fill['thickness_mm'] <= 5.0
    assert summary['rsi']['rsi_stops'] == 0
