"""multipass_planner: plans a joint's schedule on request; latches it and its markers.

Serves ``/planner/plan`` (weld_interfaces/srv/PlanSchedule), publishes the last
schedule on ``/planner/schedule`` (WeldSchedule, LATCHED_QOS) and its bead
cross-sections and torch directions on ``/planner/markers`` (MarkerArray,
LATCHED_QOS, frame ``seam_<joint_sequence>`` unless ``marker_frame`` is set).

Planning takes milliseconds (bench/bench_planner.py), so the service answers
in its callback.

Parameters:
    procedure_file (string): WPS YAML; relative paths are resolved against the
        working directory, the repository and the installed share folder.
    cost_weights (double[3]): passes, consumable, time; each in [0, 1], sum 1.
    deposition_coefficient (double): a_H override, 0 keeps the procedure's.
    max_schedules (int): candidate schedules to enumerate at most.
    runners_up (int): runners-up reported.
    marker_frame (string): frame of the markers; empty: ``seam_<n>``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from visualization_msgs.msg import MarkerArray
from weld_interfaces.msg import WeldSchedule
from weld_interfaces.srv import PlanSchedule

from weld_core.errors import WeldError
from weld_core.node_runner import run_node
from weld_core.parameters import Param, declare
from weld_core.qos import LATCHED_QOS
from weld_core.units import MM_PER_M
from weld_scheduler.conversions import groove_from_features, schedule_markers, schedule_to_msg
from weld_scheduler.planner import CostWeights, PlannerOptions, plan_schedule
from weld_scheduler.wps import WeldingProcedure, load_procedure, resolve_procedure_path

DEFAULT_PROCEDURE = 'config/wps/paper_table_3_8.yaml'


class MultipassPlannerNode(Node):
    """The multi-pass planner node (one service, two latched topics)."""

    def __init__(self, **node_kwargs) -> None:
        """Create the node; ``node_kwargs`` go to rclpy's Node (e.g. ``context`` in tests)."""
        super().__init__('multipass_planner', **node_kwargs)
        declare(self, [
            Param('procedure_file', DEFAULT_PROCEDURE, 'Welding procedure (WPS) YAML; relative '
                  'to the working directory, the repository or share/weld_automation'),
            Param('cost_weights', [0.80, 0.05, 0.15], 'Cost weights [passes, consumable, '
                  'time], each in [0, 1], summing to 1 (paper: C(80 %, 5 %, 15 %))'),
            Param('deposition_coefficient', 0.0,
                  "Deposition coefficient a_H (paper 1.03); 0 keeps the procedure's", 0.0, 2.0),
            Param('max_schedules', 4096, 'Most candidate schedules enumerated per plan',
                  1, 1_000_000),
            Param('runners_up', 3, 'Runners-up reported per plan', 0, 50),
            Param('marker_frame', '', 'Frame of /planner/markers; empty: seam_<joint_sequence>'),
        ])

        self._procedures: dict[str, WeldingProcedure] = {}
        self._procedure_file = str(self.get_parameter('procedure_file').value)
        try:
            self._load(self._procedure_file)
        except WeldError as exc:      # keep serving: each request reports the problem
            self.get_logger().error(f'default procedure not loaded: {exc}')
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._schedule_pub = self.create_publisher(WeldSchedule, '/planner/schedule', LATCHED_QOS)
        self._marker_pub = self.create_publisher(MarkerArray, '/planner/markers', LATCHED_QOS)
        self._service = self.create_service(PlanSchedule, '/planner/plan', self._on_plan)
        self.get_logger().info(f'multipass_planner ready (procedure {self._procedure_file})')

    # --- parameters -------------------------------------------------------------------------

    def _load(self, path: str) -> WeldingProcedure:
        resolved = str(resolve_procedure_path(path))
        if resolved not in self._procedures:
            self._procedures[resolved] = load_procedure(resolved)
        return self._procedures[resolved]

    def _on_set_parameters(self, params) -> SetParametersResult:
        for param in params:
            if param.name == 'cost_weights':
                values = list(param.value or [])
                if len(values) != 3:
                    return SetParametersResult(
                        successful=False,
                        reason=f'cost_weights needs 3 values [passes, consumable, time], '
                               f'got {len(values)}')
                try:
                    CostWeights(*values)
                except WeldError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
            elif param.name == 'procedure_file':
                try:
                    self._load(str(param.value))
                except WeldError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
                self._procedure_file = str(param.value)
        return SetParametersResult(successful=True)

    def _procedure(self, requested: str) -> WeldingProcedure:
        procedure = self._load(requested or self._procedure_file)
        coefficient = float(self.get_parameter('deposition_coefficient').value)
        if coefficient > 0.0:
            bead = dataclasses.replace(procedure.bead_model, deposition_coefficient=coefficient)
            procedure = dataclasses.replace(procedure, bead_model=bead)
        return procedure

    # --- service ------------------------------------------------------------------------------

    def _on_plan(self, request: PlanSchedule.Request,
                 response: PlanSchedule.Response) -> PlanSchedule.Response:
        try:
            procedure = self._procedure(request.procedure_file)
            groove = groove_from_features(request.groove)
            weights = CostWeights(*self.get_parameter('cost_weights').value)
            options = PlannerOptions(
                max_schedules=int(self.get_parameter('max_schedules').value),
                runners_up=int(self.get_parameter('runners_up').value))
            completed = int(request.completed_passes)
            remaining = request.groove.remaining_area * MM_PER_M ** 2
            fill = request.groove.root_offset.value * MM_PER_M
            schedule = plan_schedule(
                groove, procedure, weights,
                fill_height_mm=fill if completed > 0 and fill > 0.0 else None,
                completed_passes=completed,
                remaining_area_mm2=remaining if completed > 0 and remaining > 0.0 else None,
                options=options)
        except WeldError as exc:
            self.get_logger().error(f'plan refused: {exc}')
            response.success = False
            response.message = str(exc)
            return response
        stamp = self.get_clock().now().to_msg()
        msg = schedule_to_msg(schedule, request.groove, request.groove.joint_sequence)
        msg.header.stamp = stamp
        frame = str(self.get_parameter('marker_frame').value) or \
            f'seam_{request.groove.joint_sequence}'
        msg.header.frame_id = frame
        self._schedule_pub.publish(msg)
        self._marker_pub.publish(schedule_markers(schedule, frame, stamp))
        response.success = True
        response.message = (f'{len(schedule.passes)} passes in {len(schedule.layers)} layers, '
                            f'C={schedule.cost.total:.4f}, {schedule.total_consumable_g:.1f} g, '
                            f'{schedule.total_arc_time_s:.0f} s arc, procedure '
                            f'{procedure.name} ({Path(procedure.source).name})')
        response.schedule = msg
        self.get_logger().info(f'planned joint {request.groove.joint_sequence}: '
                               f'{response.message}')
        return response


def main(args: list[str] | None = None) -> None:
    """Entry point of the ``multipass_planner`` console script."""
    run_node(MultipassPlannerNode, args)


if __name__ == '__main__':
    main()
