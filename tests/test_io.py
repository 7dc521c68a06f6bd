"""Tests of symquad._io: atomic writes and output folders."""

import os
import stat

import pytest

from symquad._io import atomic_write, make_dir
from symquad.errors import ParameterError


def test_atomic_write_creates_parents_and_gets_the_usual_mode(tmp_path):
    path = atomic_write(tmp_path / "a" / "b" / "f.txt", "hello")
    assert path.read_text() == "hello"
    mask = os.umask(0o022)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
    atomic_write(path, b"\x00\x01")
    assert path.read_bytes() == b"\x00\x01"
    assert sorted(p.name for p in path.parent.iterdir()) == ["f.txt"]  # no temporary files left


def test_unusable_targets_are_parameter_errors(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ParameterError, match="exists and is not a folder"):
        make_dir(blocker)
    with pytest.raises(ParameterError, match="cannot create"):
        atomic_write(blocker / "inside" / "f.txt", "x")
    with pytest.raises(ParameterError, match="cannot write"):
        atomic_write(tmp_path, "x")  # a folder is no file
