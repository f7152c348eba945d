"""Bad records, tried systematically (hypothesis): record files for `identify` and `predict` with random
column sets, NaN/inf, duplicate or decreasing time stamps, irregular sampling, constant inputs, huge or
tiny values, wrong unit options, BOMs, semicolons, tabs, comments and CRLF line ends.

Every outcome is exit 0 with complete, finite output files, or exit 2 with one line naming the
problem; never a traceback, never a NaN written, never a partial or overwritten output.
"""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from piezostage.cli import main
from piezostage.identification import load_model

FS = 2000.0
SENTINEL = "previous output\n"
#: how a record can go wrong (each drawn as often as a clean record)
FAULTS = ("none", "nan", "inf", "text_cell", "empty_cell", "short_row", "long_row", "duplicate_time",
          "decreasing_time", "irregular_time", "constant_input", "huge", "tiny", "no_header", "duplicate_column",
          "empty", "header_only", "few_rows", "binary")


@st.composite
def records(draw, *, with_output: bool):
    n = draw(st.integers(8, 160))
    fault = draw(st.sampled_from(FAULTS))
    cycles = draw(st.sampled_from([0.5, 1.5, 3.0]))
    t = np.arange(n) / FS
    ph = 2 * np.pi * cycles * np.arange(n) / n
    u = 3.0 + 2.0 * np.sin(ph)
    y = 1e-6 * (u + 0.3 * np.sin(ph - 0.5))                     # [m]
    out_unit = draw(st.sampled_from(["m", "um", "nm", "mm", "furlong"]))
    in_unit = draw(st.sampled_from(["V", "V", "N", "A"]))
    scale = {"m": 1.0, "um": 1e6, "nm": 1e9, "mm": 1e3}.get(out_unit, 1.0)
    cols = {"t": t, "u": u, "y": y * scale}
    if fault == "constant_input":
        cols["u"] = np.full(n, 2.5)
    elif fault == "huge":
        cols["u"] = u * 1e200
        cols["y"] = y * 1e250
    elif fault == "tiny":
        cols["u"] = u * 1e-300
        cols["y"] = y * 1e-300
    elif fault == "duplicate_time" and n > 3:
        cols["t"] = t.copy()
        cols["t"][n // 2] = cols["t"][n // 2 - 1]
    elif fault == "decreasing_time":
        cols["t"] = t[::-1].copy()
    elif fault == "irregular_time":
        cols["t"] = np.sort(t + np.random.default_rng(n).uniform(0, 0.4 / FS, n))
    names = ["t", "u"] + (["y"] if with_output else [])
    extra = draw(st.lists(st.sampled_from(["temp", "y2", "time", "T"]), max_size=2, unique=True))
    for e in extra:
        cols[e] = np.linspace(0.0, 1.0, n)
        names.append(e)
    order = draw(st.permutations(names))
    drop_time = draw(st.booleans())
    if drop_time:
        order = [c for c in order if c != "t"]
    rows = [[repr(float(cols[c][i])) for c in order] for i in range(n)]
    bad_row = draw(st.integers(0, n - 1))
    bad_column = None                                           # the column a bad cell is in
    if fault == "nan":
        bad_column = "u"
        rows[bad_row][order.index("u")] = "nan"
    elif fault == "inf":
        bad_column = draw(st.sampled_from([c for c in order if c in ("u", "y", "t")]))
        rows[bad_row][order.index(bad_column)] = "-inf"
    elif fault == "text_cell":
        bad_column = order[0]
        rows[bad_row][0] = "abc"
    elif fault == "empty_cell":
        bad_column = order[-1]
        rows[bad_row][-1] = ""
    elif fault == "short_row":
        rows[bad_row] = rows[bad_row][:-1]
    elif fault == "long_row":
        rows[bad_row] = rows[bad_row] + ["1.0"]
    elif fault == "few_rows":
        rows = rows[:draw(st.integers(1, 7))]
    header = list(order)
    if fault == "duplicate_column":
        header[-1] = header[0]
    delim = draw(st.sampled_from([",", ";", "\t", " "]))
    lines = [] if fault == "no_header" else [delim.join(header)]
    lines += [delim.join(r) for r in rows]
    if fault == "header_only":
        lines = lines[:1]
    comments = draw(st.sampled_from(["none", "top", "middle"]))
    if comments == "top":
        lines.insert(0, "# recorded on the bench")
    elif comments == "middle" and len(lines) > 2:
        lines.insert(len(lines) // 2, "# a note")
    eol = draw(st.sampled_from(["\n", "\r\n"]))
    text = eol.join(lines) + eol
    if fault == "empty":
        text = ""
    if draw(st.booleans()):
        text = "\ufeff" + text
    data = text.encode("utf-8") if fault != "binary" else b"\x00\x01garbage" + text.encode()
    fs = None if not drop_time else draw(st.sampled_from([FS, FS * 1.5]))
    if not drop_time and draw(st.integers(0, 4)) == 0:
        fs = draw(st.sampled_from([FS, 3 * FS]))      # a second time base: must agree
    return {"data": data, "fs": fs, "out_unit": out_unit, "in_unit": in_unit, "fault": fault, "columns": list(order),
            "bad_column": bad_column, "comment": comments}


#: faults that no record survives, whichever columns it has: (fault, what the one-line error says)
ALWAYS_REFUSED = {"nan": "", "inf": "", "huge": "", "empty": "", "header_only": "", "binary": "", "no_header": "",
                  "few_rows": "", "short_row": "", "long_row": "", "duplicate_column": "duplicate column"}
#: faults of the time stamps: refused when the record's time column is the one made bad
TIME_FAULTS = ("duplicate_time", "decreasing_time", "irregular_time")


def must_refuse(rec, *, identify: bool) -> str | None:
    """the words the one-line error must hold when ``rec`` (with its options) has to be refused; None
    when the record is usable or the test leaves the outcome open (e.g. a bad cell in a column no
    option selects, a tiny but valid signal)"""
    if identify and rec["in_unit"] not in ("V", "N"):
        return "--input-unit"                       # the options are checked before the file is read
    if identify and rec["out_unit"] not in ("m", "mm", "um", "nm"):
        return "--output-unit"
    fault = rec["fault"]
    if len(rec["columns"]) == 1 and fault in ("duplicate_column", "short_row", "empty_cell"):
        return None                                 # one column: no second name to repeat; a cell dropped is a blank line
    if fault in ALWAYS_REFUSED:
        return ALWAYS_REFUSED[fault]
    used = {"u", "t"} | ({"y"} if identify else set())
    if fault in ("text_cell", "empty_cell") and rec["bad_column"] in used:
        return ""
    if fault in TIME_FAULTS and "t" in rec["columns"]:
        # not increasing / not uniform: never a silent resample (a '#' line amid the rows may be refused first)
        return "time column 't' is not" if rec["comment"] != "middle" else ""
    if fault == "constant_input" and identify:
        return ""                                   # a constant input excites nothing to identify
    return None


def _run(args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(args)
        except BaseException as exc:  # noqa: BLE001 - any escape is the failure this test looks for
            raise AssertionError(f"{args}: {type(exc).__name__} escaped: {exc}") from exc
    return rc, out.getvalue(), err.getvalue()


def _assert_refused(rc, err, args):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, (args, rc, err)
    assert len(lines) == 1 and lines[0].startswith("error: "), (args, err)
    assert "Traceback" not in err and "np.float64" not in err, (args, err)


def _finite_json(obj) -> bool:
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(_finite_json(v) for v in obj.values())
    if isinstance(obj, list):
        return all(_finite_json(v) for v in obj)
    return True


_SETTINGS = settings(max_examples=200, deadline=None, database=None,
                     suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                            HealthCheck.data_too_large])


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    """a model fitted to a clean record (predict's input)"""
    folder = tmp_path_factory.mktemp("model")
    n = 400
    t = np.arange(n) / FS
    u = 3.0 + 2.0 * np.sin(2 * np.pi * 10 * t)
    y = 1e-6 * (u + 0.3 * np.sin(2 * np.pi * 10 * t - 0.5))
    rec = folder / "clean.csv"
    np.savetxt(rec, np.column_stack([t, u, y]), delimiter=",", header="t,u,y", comments="")
    out = folder / "model.json"
    rc, _, err = _run(["identify", str(rec), "--family", "prandtl-ishlinskii", "--input", "u", "--output", "y",
                       "--out", str(out), "--quiet"])
    assert rc == 0, err
    return out


@_SETTINGS
@given(rec=records(with_output=True), suffix=st.sampled_from([".csv", ".txt", ".dat"]))
def test_identify_on_any_record_writes_a_valid_model_or_says_why(rec, suffix, tmp_path_factory):
    folder = tmp_path_factory.mktemp("identify")
    path = folder / f"record{suffix}"
    path.write_bytes(rec["data"])
    out = folder / "model.json"
    out.write_text(SENTINEL)
    args = ["identify", str(path), "--family", "prandtl-ishlinskii", "--input", "u", "--output", "y",
            "--input-unit", rec["in_unit"], "--output-unit", rec["out_unit"], "--out", str(out), "--quiet"]
    if rec["fs"] is not None:
        args += ["--fs", repr(rec["fs"])]
    rc, _, err = _run(args)
    words = must_refuse(rec, identify=True)
    if words is not None:
        assert rc == 2 and words in err, (rec["fault"], words, err)
    if rc == 0:
        doc = json.loads(out.read_text())
        assert _finite_json(doc), "a model with a non-finite number was written"
        m = load_model(out)
        assert np.all(np.isfinite(m.simulate(np.full(16, 3.0), dt=1.0 / FS)))
        assert not list(folder.glob(".*.tmp"))
    else:
        _assert_refused(rc, err, args)
        assert out.read_text() == SENTINEL, "a refused run touched the output"
        assert not out.with_suffix(".png").exists() and not list(folder.glob(".*.tmp"))


@_SETTINGS
@given(rec=records(with_output=False), x0=st.sampled_from([None, "0", "nan", "1,2", "abc"]))
def test_predict_on_any_record_writes_a_finite_prediction_or_says_why(rec, x0, model_file, tmp_path_factory):
    folder = tmp_path_factory.mktemp("predict")
    path = folder / "input.csv"
    path.write_bytes(rec["data"])
    out = folder / "prediction.csv"
    out.write_text(SENTINEL)
    args = ["predict", str(model_file), str(path), "--input", "u", "--out", str(out)]
    if rec["fs"] is not None:
        args += ["--fs", repr(rec["fs"])]
    if x0 is not None:
        args += ["--x0", x0]
    rc, _, err = _run(args)
    words = must_refuse(rec, identify=False)
    if words is not None:
        assert rc == 2 and words in err, (rec["fault"], words, err)
    if rc == 0:
        lines = out.read_text().splitlines()
        assert lines[0].startswith("t_s,y_pred_")
        values = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
        assert values.shape[0] == len(lines) - 1 >= 8 and np.all(np.isfinite(values))
    else:
        _assert_refused(rc, err, args)
        assert out.read_text() == SENTINEL, "a refused run touched the output"
