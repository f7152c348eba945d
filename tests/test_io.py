"""Atomic writes: complete files only, old or new, no temporary files left behind."""

import os
import stat

import numpy as np
import pytest

from piezostage import io as pio
from piezostage.errors import DataError


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2-exchange", "os.replace"])
def test_replace_existing_file(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(pio, "_RENAMEAT2", None)
    elif pio._RENAMEAT2 is None:
        pytest.skip("renameat2 is not available on this system")
    target = tmp_path / "result.bin"
    pio.atomic_write_bytes(target, b"old contents, longer than the new ones")
    hardlink = tmp_path / "other-name.bin"
    os.link(target, hardlink)
    pio.atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"new"
    # the old inode is untouched (the name was swapped, the old file was not rewritten in place)
    assert hardlink.read_bytes() == b"old contents, longer than the new ones"
    assert _leftovers(tmp_path) == []
    assert stat.S_IMODE(target.stat().st_mode) == pio._FILE_MODE


def test_exchange_is_used_where_available(tmp_path, monkeypatch):
    """the fast path really runs (and a renameat2 failure other than "unsupported" is an error)"""
    if pio._RENAMEAT2 is None:
        pytest.skip("renameat2 is not available on this system")
    calls = []
    real = pio._RENAMEAT2

    def spy(*args):
        calls.append(args)
        return real(*args)

    monkeypatch.setattr(pio, "_RENAMEAT2", spy)
    target = tmp_path / "a.json"
    pio.write_json(target, {"a": 1})          # new file: plain rename
    assert calls == []
    pio.write_json(target, {"a": 2})          # existing file: exchanged
    assert len(calls) == 1
    assert target.read_text() == '{\n  "a": 2\n}\n'


def test_unsupported_exchange_falls_back(tmp_path, monkeypatch):
    import ctypes
    import errno

    def unsupported(*args):
        ctypes.set_errno(errno.EINVAL)
        return -1

    monkeypatch.setattr(pio, "_RENAMEAT2", unsupported)
    target = tmp_path / "r.npz"
    pio.write_npz(target, {"a": np.arange(3.0)})
    pio.write_npz(target, {"a": np.arange(4.0)})
    with np.load(target) as f:
        assert f["a"].tolist() == [0.0, 1.0, 2.0, 3.0]
    assert _leftovers(tmp_path) == []


def test_directory_in_the_way_is_not_swapped(tmp_path):
    target = tmp_path / "simulation.csv"
    target.mkdir()
    (target / "keep").write_text("x")
    with pytest.raises(OSError):
        pio.atomic_write_bytes(target, b"data")
    assert (target / "keep").read_text() == "x"
    assert _leftovers(tmp_path) == []


def test_non_finite_values_are_refused(tmp_path):
    with pytest.raises(DataError, match="non-finite"):
        pio.write_json(tmp_path / "p.json", {"m": float("nan")})
    with pytest.raises(DataError, match="non-finite"):
        pio.write_csv(tmp_path / "s.csv", {"t": np.array([0.0, np.inf])})
    assert list(tmp_path.iterdir()) == []
