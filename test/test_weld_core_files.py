"""weld_core.files: atomic writes leave the old file or the whole new one, with the umask's mode."""

import os
import stat

import pytest

from weld_core.files import write_text_atomic


def test_writes_the_whole_text_and_creates_the_folder(tmp_path):
    target = tmp_path / 'a' / 'b' / 'report.html'
    write_text_atomic(target, 'first')
    write_text_atomic(target, 'second')
    assert target.read_text() == 'second'
    assert [p.name for p in target.parent.iterdir()] == ['report.html']


def test_mode_follows_the_umask_not_mkstemps_0600(tmp_path):
    previous = os.umask(0o027)
    try:
        path = write_text_atomic(tmp_path / 'summary.json', '{}')
    finally:
        os.umask(previous)
    assert stat.S_IMODE(path.stat().st_mode) == 0o640


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / 'schedule.yaml'
    write_text_atomic(target, 'old')
    with pytest.raises(TypeError):
        write_text_atomic(target, b'not text')          # bytes: the write fails midway
    assert target.read_text() == 'old'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['schedule.yaml']
