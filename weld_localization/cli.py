"""``weld calibrate camera``, ``hand-eye`` and ``collect``, and ``weld localize``."""

from __future__ import annotations

import argparse
import json
import os
import sys

from weld_core.errors import WeldError


def _gate(command: str, warnings: list[str], refusal: str | None, force: bool) -> bool:
    """Report a calibration's verdict; False when it is refused (and not forced)."""
    for warning in warnings:
        print(f'weld calibrate {command}: warning: {warning}', file=sys.stderr)
    if refusal is None:
        return True
    if force:
        print(f'weld calibrate {command}: warning (written anyway, --force): {refusal}',
              file=sys.stderr)
        return True
    print(f'weld calibrate {command}: error: refused, nothing written: {refusal}',
          file=sys.stderr)
    return False


def _camera(args: argparse.Namespace) -> int:
    from weld_localization.camera_calibration import (calibrate_camera_from_directory,
                                                      camera_verdict, parse_board,
                                                      write_camera_info)
    try:
        board = parse_board(args.board)
        calibration = calibrate_camera_from_directory(args.images, board, args.square,
                                                      args.camera_name)
        if not _gate('camera', *camera_verdict(calibration), args.force):
            return 2
        write_camera_info(args.out, calibration)
    except WeldError as exc:
        print(f'weld calibrate camera: error: {exc}', file=sys.stderr)
        return 2
    summary = calibration.to_dict()
    summary['out'] = args.out
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        k = calibration.camera_matrix
        print(f'fx {k[0, 0]:.2f}  fy {k[1, 1]:.2f}  cx {k[0, 2]:.2f}  cy {k[1, 2]:.2f} px')
        print('distortion k1 k2 p1 p2 k3: ' + ' '.join(f'{v:.5f}' for v in calibration.distortion))
        print(f'RMS reprojection error {calibration.rms_px:.4f} px over '
              f'{len(calibration.per_image_rms_px)} images')
        for name, rms in calibration.per_image_rms_px.items():
            print(f'  {name}: {rms:.4f} px')
        for name, reason in calibration.rejected.items():
            print(f'  not used: {name}: {reason}')
        print(f'written {args.out}')
    return 0


def _relative(path: str, folder: str) -> str:
    """An image path as the poses file names it (relative to its folder when inside it)."""
    relative = os.path.relpath(path, folder)
    return path if relative.startswith('..') else relative


def _hand_eye(args: argparse.Namespace) -> int:
    from weld_localization.camera_calibration import parse_board, read_camera_info
    from weld_localization.hand_eye import (calibrate_hand_eye, hand_eye_verdict, read_pose_file,
                                            resolve_records, write_hand_eye)
    rejected: dict[str, str] = {}
    folder = os.path.dirname(os.path.abspath(args.poses))
    try:
        records = read_pose_file(args.poses)
        board = parse_board(args.board) if args.board else None
        camera = read_camera_info(args.camera) if args.camera else None
        gripper, target, skipped = resolve_records(records, board, args.square, camera,
                                                   args.max_rms_px)
        rejected = {_relative(k, folder): v for k, v in skipped.items()}
        result = calibrate_hand_eye(gripper, target, args.method)
        if not _gate('hand-eye', *hand_eye_verdict(result), args.force):
            return 2
        if args.out:
            write_hand_eye(args.out, result)
    except WeldError as exc:
        print(f'weld calibrate hand-eye: error: {exc}', file=sys.stderr)
        for name, reason in rejected.items():   # why poses are missing is part of the error
            print(f'  not used: {name}: {reason}', file=sys.stderr)
        return 2
    summary = result.to_dict()
    summary['rejected'] = rejected
    summary['out'] = args.out
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        x, y, z, a, b, c = result.camera_in_tcp.to_kuka()
        print(f'camera in tcp (gHe, {result.method}): X {x:.3f} Y {y:.3f} Z {z:.3f} mm, '
              f'A {a:.3f} B {b:.3f} C {c:.3f} deg')
        print(f'residual over pose pairs: {result.translation_error_mm:.4f} mm, '
              f'{result.rotation_error_rad:.5f} rad ({result.motion.poses} poses)')
        for name, reason in rejected.items():
            print(f'  not used: {name}: {reason}')
        if args.out:
            print(f'written {args.out}')
    for warning in result.motion.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    return 0


def _config_dir():
    from pathlib import Path
    return Path(__file__).resolve().parents[1] / 'config'


def _collect(args: argparse.Namespace) -> int:
    from weld_localization.calibration_collect import run_collection
    try:
        summary = run_collection(args, say=(lambda _text: None) if args.json else print)
    except WeldError as exc:
        print(f'weld calibrate collect: error: {exc}', file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary, indent=2))
    return 0 if summary['written'] else 2


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``calibrate`` (``camera``, ``hand-eye``) and ``localize``."""
    from weld_localization import localize_cli
    localize_cli.register(subparsers)
    parser = subparsers.add_parser('calibrate', help='camera and hand-eye calibration')
    sub = parser.add_subparsers(dest='calibrate_command', required=True)

    camera = sub.add_parser('camera', help='intrinsics and distortion from checkerboard images')
    camera.add_argument('--images', required=True, help='folder of checkerboard images')
    camera.add_argument('--board', required=True,
                        help='inner corners COLSxROWS, as OpenCV counts them (e.g. 9x6)')
    camera.add_argument('--square', required=True, type=float, help='square edge, mm')
    camera.add_argument('--out', required=True, help='camera_info YAML to write')
    camera.add_argument('--camera-name', default='camera', help='camera_name in the YAML')
    camera.add_argument('--json', action='store_true', help='print the result as JSON')
    camera.add_argument('--force', action='store_true',
                        help='write the result even when its residuals refuse it')
    camera.set_defaults(func=_camera)

    hand_eye = sub.add_parser('hand-eye', help='eye-in-hand AX=XB calibration (gHe)')
    hand_eye.add_argument('--poses', required=True,
                          help='YAML or CSV of TCP poses with target poses or images')
    hand_eye.add_argument('--method', default='tsai',
                          choices=['tsai', 'park', 'horaud', 'andreff', 'daniilidis'])
    hand_eye.add_argument('--board', help='inner corners COLSxROWS (poses given by image)')
    hand_eye.add_argument('--square', type=float, help='square edge, mm (poses given by image)')
    hand_eye.add_argument('--camera', help='camera_info YAML (poses given by image)')
    hand_eye.add_argument('--max-rms-px', type=float, default=2.0,
                          help='skip images whose board pose fits worse (RMS px, default 2)')
    hand_eye.add_argument('--out', help='hand-eye YAML to write')
    hand_eye.add_argument('--json', action='store_true', help='print the result as JSON')
    hand_eye.add_argument('--force', action='store_true',
                          help='write the result even when its residuals refuse it')
    hand_eye.set_defaults(func=_hand_eye)

    cell = _config_dir() / 'cell'
    collect = sub.add_parser(
        'collect', help='drive the robot over a checkerboard, take the views and calibrate '
                        'camera and hand-eye (a graph that is up: weld up sim | cell)')
    collect.add_argument('--target', default=str(cell / 'calibration_target.yaml'),
                         help="the board and its pose in base (YAML; default %(default)s)")
    collect.add_argument('--out', required=True, help='folder for the views, poses.yaml, '
                                                      'camera_info.yaml and hand_eye.yaml')
    collect.add_argument('--count', type=int, default=15, help='views (default %(default)s)')
    collect.add_argument('--seed', type=int, default=1, help='seed of the view directions')
    collect.add_argument('--hand-eye', default=str(cell / 'hand_eye.yaml'),
                         help='nominal hand-eye the views are aimed with')
    collect.add_argument('--camera', default=str(cell / 'camera_info.yaml'),
                         help='nominal camera_info the views are aimed with')
    collect.add_argument('--speed', type=float, default=50.0, help='move speed, mm/s')
    collect.add_argument('--method', default='park',
                         choices=['tsai', 'park', 'horaud', 'andreff', 'daniilidis'])
    collect.add_argument('--truth', help="a folder with the true camera_info.yaml and "
                                         "hand_eye.yaml (the simulator's) to compare with")
    collect.add_argument('--force', action='store_true',
                         help='write the results even when their residuals refuse them')
    collect.add_argument('--json', action='store_true', help='print the result as JSON')
    collect.set_defaults(func=_collect)


def main(argv: list[str] | None = None) -> int:
    """Run ``calibrate ...`` or ``localize ...`` without the rest of ``weld`` (tests, scripts).

    Args:
        argv: The arguments after ``weld``, e.g. ``['calibrate', 'camera', ...]``.

    Returns:
        The subcommand's exit code (0 success, 2 user error).
    """
    parser = argparse.ArgumentParser(prog='weld')
    register(parser.add_subparsers(dest='command', required=True))
    args = parser.parse_args(argv)
    return args.func(args)
