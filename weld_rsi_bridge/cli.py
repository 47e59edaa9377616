"""``weld`` subcommands of the RSI bridge.

* ``weld rsi-config FILE [--mode relative|absolute]``: validate an
  RSI_EthernetConfig.xml as the bridge reads it, print the PC's port and
  SENTYPE, the fields each way, one example ``<Rob>`` and ``<Sen>`` datagram
  exactly as they go on the wire, and warnings (HOLDON against the mode, no
  stop field). A bad file prints the reason naming the field, exit code 2.
"""

from __future__ import annotations

import argparse
import sys

from weld_core.errors import WeldError
from weld_rsi_bridge.protocol import field_key, load_rsi_config, rob_format, sen_format


def config_warnings(config, mode: str, stop_tag: str = 'Stop') -> list[str]:
    """What an integrator should fix in a config for ``mode`` (empty when fine)."""
    warnings = []
    keys = [field_key(n, a) for n, a, _ in config.receive_fields()]
    missing = [f'RKorr.{a}' for a in 'XYZABC' if f'RKorr.{a}' not in keys]
    if missing:
        warnings.append(f'RECEIVE lacks {", ".join(missing)}: the bridge corrects with RKorr')
    holdon = config.receive_holdon()
    korr = [holdon.get(f'RKorr.{a}') for a in 'XYZABC' if f'RKorr.{a}' in holdon]
    if mode == 'absolute' and not all(korr):
        warnings.append('absolute mode needs HOLDON="1" on RKorr: a late cycle would jump back '
                        'to the RSI start pose')
    if mode == 'relative' and any(korr):
        warnings.append('relative mode with HOLDON="1" on RKorr repeats the last increment on '
                        'every late cycle; HOLDON="0" holds position')
    if stop_tag not in keys:
        warnings.append(f'RECEIVE has no {stop_tag!r} field: /rsi/stop can only hold the robot')
    if 'RIst.X' not in [field_key(n, a) for n, a, _ in config.send_fields()]:
        warnings.append('SEND lacks DEF_RIst: the bridge needs the measured pose')
    if config.onlysend:
        warnings.append('ONLYSEND is TRUE: the controller ignores every answer')
    return warnings


def _rsi_config(args: argparse.Namespace) -> int:
    try:
        config = load_rsi_config(args.file)
    except WeldError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    rob, sen = rob_format(config), sen_format(config)
    print(f'{args.file}: the controller sends to {config.ip_number}:{config.port}, '
          f'SENTYPE {config.sentype!r}, ONLYSEND {config.onlysend}')
    print(f'  robot -> PC: {", ".join(rob.keys)}, IPOC')
    print(f'  PC -> robot: {", ".join(sen.keys)}, IPOC')
    print('  example <Rob>: ' + rob.format(tuple(0 for _ in rob.keys), 435413237).decode())
    print('  example <Sen>: ' + sen.format(tuple(0 for _ in sen.keys), 435413237).decode())
    warnings = config_warnings(config, args.mode)
    for warning in warnings:
        print(f'  warning: {warning}')
    return 1 if warnings and args.strict else 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``rsi-config`` to the ``weld`` command."""
    p = subparsers.add_parser('rsi-config', help='check an RSI_EthernetConfig.xml for the bridge')
    p.add_argument('file', help='RSI_EthernetConfig.xml')
    p.add_argument('--mode', choices=('relative', 'absolute'), default='relative',
                   help='RSI_ON mode of the KRL program (default relative)')
    p.add_argument('--strict', action='store_true', help='exit 1 when there are warnings')
    p.set_defaults(func=_rsi_config)
