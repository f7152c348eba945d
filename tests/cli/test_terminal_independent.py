"""Output that does not depend on the terminal: every error is one unwrapped line whatever the width
(COLUMNS), the path lengths or whether stderr is a terminal, and numbers in it read plainly."""

import os
import subprocess
import sys

import numpy as np
import pytest

from piezostage._validation import finite_array, plain, real
from piezostage.cli import main
from piezostage.errors import DataError, ParameterError, plain_text
from runenv import python_env



def _errors(capsys) -> list[str]:
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


@pytest.mark.parametrize("columns", ["20", "40", "300"])
def test_usage_errors_are_one_line_naming_the_option_and_the_help(columns, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", columns)
    assert main(["simulate", "--no-such-option-anywhere"]) == 2
    (line,) = _errors(capsys)
    assert line == "error: No such option: --no-such-option-anywhere (see 'piezostage simulate --help')"
    assert main(["no-such-command"]) == 2
    (line,) = _errors(capsys)
    assert line.startswith("error: No such command 'no-such-command'") and "piezostage --help" in line
    assert main(["monte-carlo", "--reference", "multi", "--out", "x"]) == 2   # a required option missing
    (line,) = _errors(capsys)
    assert "--controller" in line and line.startswith("error: Missing option")


@pytest.mark.parametrize("columns", ["20", "300"])
def test_a_long_path_is_not_split_across_lines(tmp_path, columns, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", columns)
    deep = tmp_path.joinpath(*["a-rather-long-folder-name"] * 8) / "controller-that-does-not-exist.json"
    assert main(["monte-carlo", "--controller", str(deep), "--reference", "multi", "--out", str(tmp_path / "o")]) == 2
    (line,) = _errors(capsys)
    assert str(deep) in line and line.startswith("error: ")


def test_in_a_subprocess_with_a_narrow_terminal_the_error_is_still_one_line(tmp_path):
    """the real script: stderr a pipe, COLUMNS=20, a long path"""
    deep = tmp_path.joinpath(*["another-long-folder-name"] * 6) / "records.csv"
    env = python_env({"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "TERM": "xterm"}, COLUMNS="20")
    res = subprocess.run([sys.executable, "-m", "piezostage.cli", "identify", str(deep), "--family", "hfm", "--input", "u", "--output", "y", "--out", str(tmp_path / "m.json")],
                         capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    (line,) = res.stderr.strip().splitlines()
    assert str(deep) in line


def test_numbers_in_messages_are_plain():
    assert plain(np.float64("nan")) == "nan" and plain(np.float32(0.5)) == "0.5" and plain(np.int64(7)) == "7"
    assert plain(np.bool_(True)) == "True" and plain((np.float64(1.0), 2)) == "(1.0, 2)"
    assert plain(np.array([1.0, np.inf])) == "[1.0, inf]" and plain("text") == "'text'"
    with pytest.raises(ParameterError) as e:
        finite_array("u", np.array([0.0, np.nan]))
    assert str(e.value) == "u must be finite; entry 1 is nan"
    with pytest.raises(ParameterError) as e:
        real("gain", np.float64(-2.0), positive=True)
    assert str(e.value) == "gain must be > 0, got -2"
    # whatever a message was built from, a piezostage error reads its numbers plainly
    msg = f"value {np.float64(np.nan)!r}, count {np.int64(3)!r}, pair {(np.float32(1.5), np.uint8(2))!r}"
    assert "np." in msg
    assert str(DataError(msg)) == "value nan, count 3, pair (1.5, 2)"
    assert plain_text("np.float64(-1e-05) and np.longdouble(2.0)") == "-1e-05 and 2.0"
