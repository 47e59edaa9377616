"""``weld bag record|play|info|reindex``: rosbag2 MCAP bags without ros2cli.

``record`` and ``play`` create a short-lived node of their own; ``info`` and
``reindex`` are pure file operations.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from datetime import datetime
from pathlib import Path

from weld_bringup.bag import BagError, BagInfo, bag_info, reindex, verify_bag


def _print_info(info: BagInfo) -> None:
    def stamp(ns: int) -> str:
        if not ns:
            return '-'
        return f'{datetime.fromtimestamp(ns * 1e-9).isoformat(sep=" ", timespec="milliseconds")}' \
               f' ({ns * 1e-9:.9f})'

    state = {'closed': 'closed cleanly',
             'recovered': 'NOT closed (recorder died) or truncated: read up to the last whole '
                          'chunk of ' + ', '.join(info.recovered_files)
                          + ' (weld bag reindex makes it complete)' if info.recovered_files else
                          'NOT closed (recorder died); every file readable',
             'reindexed': 'recovered and reindexed'}.get(info.state, info.state)
    if not info.metadata_version:
        state += ('; no metadata.yaml: described from the .mcap files '
                  '(weld bag reindex writes one)')
    size = info.size_bytes
    unit = next(u for u, s in (('GiB', 2**30), ('MiB', 2**20), ('KiB', 2**10), ('B', 1))
                if size >= s or s == 1)
    scale = {'GiB': 2**30, 'MiB': 2**20, 'KiB': 2**10, 'B': 1}[unit]
    lines = [
        f'Files:             {", ".join(info.files)}',
        f'Bag size:          {size / scale:.1f} {unit}',
        f'Storage id:        {info.storage} (metadata version {info.metadata_version or "none"})',
        f'State:             {state}',
        f'Duration:          {info.duration_s:.3f}s',
        f'Start:             {stamp(info.start_ns)}',
        f'End:               {stamp(info.end_ns)}',
        f'Messages:          {info.message_count}',
    ]
    width = max((len(t.name) for t in info.topics), default=0)
    for index, topic in enumerate(info.topics):
        head = 'Topic information: ' if index == 0 else ' ' * 19
        lines.append(f'{head}Topic: {topic.name:{width}s} | Type: {topic.msgtype} | '
                     f'Count: {topic.message_count} | Serialization Format: cdr')
    print('\n'.join(lines))


def cmd_info(args: argparse.Namespace) -> int:
    """``weld bag info BAG [--json]``."""
    try:
        info = bag_info(args.bag)
        if args.verify:
            verify_bag(args.bag)   # a damaged chunk is not in the metadata
    except BagError as error:
        print(f'weld bag info: error: {error}', file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(info.to_dict(), indent=2))
    else:
        _print_info(info)
    return 0


def cmd_reindex(args: argparse.Namespace) -> int:
    """``weld bag reindex BAG``: make a bag left by a dead recorder complete."""
    try:
        info = reindex(args.bag)
    except BagError as error:
        print(f'weld bag reindex: error: {error}', file=sys.stderr)
        return 1
    print(f'{info.path}: {info.message_count} messages in {len(info.files)} file(s), '
          f'state {info.state}')
    return 0


class _Stop(Exception):
    pass


def _raise_stop(_signum, _frame) -> None:
    raise _Stop()


def _node(name: str, use_sim_time: bool):
    import rclpy
    from rclpy.parameter import Parameter

    rclpy.init(args=None)
    return rclpy, rclpy.create_node(name, parameter_overrides=[
        Parameter('use_sim_time', value=use_sim_time)])


def cmd_record(args: argparse.Namespace) -> int:
    """``weld bag record [-o DIR] TOPIC... | --all [--exclude REGEX]``."""
    if not args.all and not args.topics:
        print('weld bag record: error: name topics to record, or --all', file=sys.stderr)
        return 2
    if args.all and args.topics:
        print('weld bag record: error: give topics or --all, not both', file=sys.stderr)
        return 2
    output = Path(args.output or datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S'))
    if output.exists():
        print(f'weld bag record: error: {output} exists already; not overwriting it',
              file=sys.stderr)
        return 1
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from weld_bringup.recorder import BagRecorder

    rclpy, node = _node(f'weld_bag_recorder_{__import__("os").getpid()}', args.use_sim_time)
    previous = signal.signal(signal.SIGTERM, _raise_stop)
    recorder = None
    try:
        recorder = BagRecorder(node, output, topics=args.topics or None, exclude=args.exclude,
                               include_hidden=args.include_hidden,
                               writer_options={'split_s': args.split_s, 'flush_s': args.flush_s,
                                               'compression': args.compression})
        recorder.start()
        print(f'recording to {output} (Ctrl-C to stop)', flush=True)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + args.duration if args.duration else None
        try:
            while rclpy.ok() and (deadline is None or time.monotonic() < deadline):
                executor.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, _Stop, ExternalShutdownException):
            pass
        info = recorder.stop()
        recorder = None
        print(f'recorded {info.message_count} messages on {len(info.topics)} topics '
              f'to {output}', flush=True)
        return 0
    except BagError as error:
        print(f'weld bag record: error: {error}', file=sys.stderr)
        return 1
    finally:
        if recorder is not None:
            try:
                recorder.stop()
            except BagError:
                pass
        signal.signal(signal.SIGTERM, previous)
        node.destroy_node()
        rclpy.try_shutdown()


def cmd_play(args: argparse.Namespace) -> int:
    """``weld bag play BAG [--rate R | --fast] [--clock] [--topics ...] [--loop]``."""
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from weld_bringup.recorder import BagPlayer

    try:
        info = bag_info(args.bag)  # a clear error before any node exists
    except BagError as error:
        print(f'weld bag play: error: {error}', file=sys.stderr)
        return 1
    if info.recovered_files:
        print(f'weld bag play: warning: {", ".join(info.recovered_files)} not closed or '
              'truncated: playing what was salvaged up to the last whole chunk',
              file=sys.stderr)
    rclpy, node = _node(f'weld_bag_player_{__import__("os").getpid()}', False)
    previous = signal.signal(signal.SIGTERM, _raise_stop)
    player = None
    try:
        player = BagPlayer(node, args.bag, rate=args.rate, fast=args.fast,
                           publish_clock=args.clock, topics=args.topics, loop=args.loop)
        for topic, reason in player.skipped.items():
            print(f'weld bag play: not playing {topic}: {reason}', file=sys.stderr)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        if args.wait_for_subscribers:
            end = time.monotonic() + args.wait_for_subscribers
            while time.monotonic() < end and not player.wait_for_subscribers(0.0):
                executor.spin_once(timeout_sec=0.05)
        player.start(delay_s=args.delay)
        print(f'playing {args.bag}: {player.info.message_count} messages on '
              f'{len(player.topics)} topics', flush=True)
        try:
            while rclpy.ok() and not player.done:
                executor.spin_once(timeout_sec=0.05)
        except (KeyboardInterrupt, _Stop, ExternalShutdownException):
            pass
        player.stop()
        if player.error is not None:
            print(f'weld bag play: error: {player.error}', file=sys.stderr)
            return 1
        if not player.wait_for_delivery(timeout_s=10.0):
            print('weld bag play: warning: not every reliable subscriber acknowledged the '
                  'last messages within 10 s', file=sys.stderr)
        print(f'published {player.published} messages', flush=True)
        return 0
    except BagError as error:
        print(f'weld bag play: error: {error}', file=sys.stderr)
        return 1
    finally:
        if player is not None:
            player.stop()
        signal.signal(signal.SIGTERM, previous)
        node.destroy_node()
        rclpy.try_shutdown()


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``weld bag`` with ``record``, ``play``, ``info`` and ``reindex``."""
    bag = subparsers.add_parser('bag', help='record, play and describe rosbag2 MCAP bags')
    sub = bag.add_subparsers(dest='bag_command', metavar='ACTION', required=True)

    record = sub.add_parser('record', help='record topics to a bag (Ctrl-C stops)')
    record.add_argument('topics', nargs='*', help='topics to record')
    record.add_argument('-a', '--all', action='store_true',
                        help='record every topic, including ones that appear later')
    record.add_argument('-o', '--output', help='bag folder (default rosbag2_<date-time>)')
    record.add_argument('-e', '--exclude', help='with --all: regex of topics not to record')
    record.add_argument('--include-hidden', action='store_true',
                        help='with --all: also hidden topics (_action, _service)')
    record.add_argument('--use-sim-time', action='store_true', help='stamp with /clock time')
    record.add_argument('--split-s', type=float, default=10.0,
                        help='start a new .mcap file after this many seconds (default 10)')
    record.add_argument('--flush-s', type=float, default=1.0,
                        help='flush to disk at least this often, s (default 1)')
    record.add_argument('--compression', choices=('none', 'zstd', 'lz4'), default='none',
                        help='MCAP chunk compression (default none; zstd and lz4 are read by '
                             'rosbag2, rosbags and Foxglove)')
    record.add_argument('--duration', type=float, default=0.0,
                        help='stop after this many seconds (default: until Ctrl-C)')
    record.set_defaults(func=cmd_record)

    play = sub.add_parser('play', help='publish a bag into the graph')
    play.add_argument('bag', help='bag folder')
    speed = play.add_mutually_exclusive_group()
    speed.add_argument('-r', '--rate', type=float, default=1.0, help='speed factor (default 1)')
    speed.add_argument('--fast', action='store_true', help='as fast as possible')
    play.add_argument('--clock', action='store_true', help="publish /clock from the bag's stamps")
    play.add_argument('--topics', nargs='+', help='only these topics')
    play.add_argument('-l', '--loop', action='store_true', help='play again and again')
    play.add_argument('--delay', type=float, default=0.0, help='seconds to wait before playing')
    play.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='S',
                      help='wait up to S seconds for a subscriber on every topic')
    play.set_defaults(func=cmd_play)

    info = sub.add_parser('info', help='describe a bag')
    info.add_argument('bag', help='bag folder')
    info.add_argument('--json', action='store_true', help='print JSON')
    info.add_argument('--no-verify', dest='verify', action='store_false',
                      help='describe from metadata.yaml only (default: read every chunk and '
                           'check its CRC, so that a damaged bag is reported)')
    info.set_defaults(func=cmd_info)

    re_index = sub.add_parser('reindex', help='make a bag left by a dead recorder complete')
    re_index.add_argument('bag', help='bag folder')
    re_index.set_defaults(func=cmd_reindex)
