"""weld_core.yaml_io: the caller's error type, naming the file and the cause."""

from __future__ import annotations

import pytest

from weld_core.yaml_io import read_yaml, read_yaml_mapping


class FileProblem(Exception):
    """A caller's error type."""


def test_reads_a_document(tmp_path):
    path = tmp_path / 'a.yaml'
    path.write_text('x: 1\ny: [2, 3]\n', encoding='utf-8')
    assert read_yaml(path, FileProblem, f'test file {path}') == {'x': 1, 'y': [2, 3]}
    assert read_yaml_mapping(str(path), FileProblem, 'test file') == {'x': 1, 'y': [2, 3]}
    path.write_text('', encoding='utf-8')
    assert read_yaml(path, FileProblem, 'test file') is None


def test_missing_file(tmp_path):
    path = tmp_path / 'nope.yaml'
    with pytest.raises(FileProblem) as info:
        read_yaml(path, FileProblem, f'test file {path}')
    assert str(info.value) == f'cannot read test file {path}: No such file or directory'
    assert isinstance(info.value.__cause__, FileNotFoundError)


def test_not_utf8_and_not_yaml(tmp_path):
    path = tmp_path / 'a.yaml'
    path.write_bytes(b'x: \xff\xfe\n')
    with pytest.raises(FileProblem, match=r"^cannot read test file: 'utf-8' codec"):
        read_yaml(path, FileProblem, 'test file')
    path.write_text('x: [1, 2\n', encoding='utf-8')
    with pytest.raises(FileProblem, match=r'^test file is not valid YAML: '):
        read_yaml(path, FileProblem, 'test file')


def test_not_a_mapping(tmp_path):
    path = tmp_path / 'a.yaml'
    path.write_text('- 1\n- 2\n', encoding='utf-8')
    with pytest.raises(FileProblem, match=r'^test file must be a YAML mapping$'):
        read_yaml_mapping(path, FileProblem, 'test file')
    with pytest.raises(FileProblem, match=r'^test file must be a mapping of a, b$'):
        read_yaml_mapping(path, FileProblem, 'test file', expected='a mapping of a, b')
