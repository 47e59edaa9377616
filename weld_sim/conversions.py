"""Messages of the simulated cell <-> pure data (built on weld_core.conversions).

* ``/sim/deposits`` (std_msgs/String, latched): JSON ``{"scene": name,
  "joints": [DepositGrid.to_payload(), ...]}``: the welder's deposit state,
  which the profiler renders.
* ``/sim/ground_truth`` (std_msgs/String, latched): JSON of
  :meth:`weld_sim.scene.Scene.ground_truth` plus ``"fill"`` (per-joint deposit
  summary), mm and degrees. For tests and benchmarks only.
"""

from __future__ import annotations

import json

from std_msgs.msg import String

from weld_sim.errors import DepositStateError
from weld_sim.workpiece import DepositGrid


def deposits_to_msg(scene_name: str, deposits: dict[int, DepositGrid]) -> String:
    """Deposit grids to the /sim/deposits message."""
    return String(data=json.dumps({'scene': scene_name,
                                   'joints': [g.to_payload() for g in deposits.values()]}))


def msg_to_deposits(msg: String, scene_name: str) -> dict[int, DepositGrid]:
    """The /sim/deposits message to deposit grids by joint sequence.

    Raises:
        DepositStateError: Not JSON, another scene, or a malformed grid.
    """
    try:
        data = json.loads(msg.data)
    except (TypeError, ValueError) as exc:
        raise DepositStateError(f'/sim/deposits is not JSON: {exc}') from exc
    if not isinstance(data, dict) or data.get('scene') != scene_name:
        raise DepositStateError(f'/sim/deposits is for scene {data.get("scene")!r} '
                                f'(expected {scene_name!r})' if isinstance(data, dict)
                                else '/sim/deposits: not a JSON object')
    grids = [DepositGrid.from_payload(item) for item in data.get('joints', [])]
    return {g.sequence: g for g in grids}


def ground_truth_to_msg(truth: dict) -> String:
    """Ground-truth dict to the /sim/ground_truth message."""
    return String(data=json.dumps(truth))
