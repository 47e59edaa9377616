"""The ``weld rsi-config`` subcommand."""

from __future__ import annotations

import argparse

import pytest

from weld_rsi_bridge import cli

from conftest import REPO_ROOT

SIM = REPO_ROOT / 'config' / 'rsi' / 'sim'


def run(argv):
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


def test_valid_config_prints_datagrams(capsys):
    assert run(['rsi-config', str(SIM / 'RSI_EthernetConfig_relative.xml'), '--strict']) == 0
    out = capsys.readouterr().out
    assert 'SENTYPE \'ImFree\'' in out and '<Sen Type="ImFree"><RKorr X="0.000000"' in out
    assert 'warning' not in out


def test_mode_mismatch_warns(capsys):
    assert run(['rsi-config', str(SIM / 'RSI_EthernetConfig_relative.xml'), '--mode', 'absolute',
                '--strict']) == 1
    assert 'HOLDON="1"' in capsys.readouterr().out


@pytest.mark.parametrize('text, message', [('<ROOT>', 'well-formed'),
                                           ('<ROOT><CONFIG></CONFIG></ROOT>', 'missing CONFIG')])
def test_bad_file_is_a_clear_error(tmp_path, capsys, text, message):
    path = tmp_path / 'bad.xml'
    path.write_text(text)
    assert run(['rsi-config', str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and 'Traceback' not in err
