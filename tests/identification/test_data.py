"""Record loaders: formats, time bases, and every bad-input error names the column and the row."""

import numpy as np
import pytest

from piezostage.errors import DataError
from piezostage.identification import load_record, read_table
from piezostage.identification.data import check_cycles, count_cycles


def _write_csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


@pytest.fixture
def sine():
    t = np.arange(400) / 200.0
    u = 1.8 - 1.8 * np.cos(2 * np.pi * t)
    y = 12.5 * u - 100.0
    return t, u, y


def test_csv_roundtrip_time_column_and_units(tmp_path, sine):
    t, u, y = sine
    p = _write_csv(tmp_path / "r.csv", ["t_s", "u_V", "y_um", "junk"], zip(t, u, y, ["x"] * t.size))
    rec = load_record(p, input="u_V", output="y_um", output_unit="um")
    assert rec.fs == pytest.approx(200.0)
    np.testing.assert_allclose(rec.u, u)
    np.testing.assert_allclose(rec.y, y * 1e-6)  # converted to metres; the text column 'junk' is ignored
    assert "t_s" in rec.time_source


def test_csv_semicolon_and_fs_only(tmp_path, sine):
    t, u, y = sine
    p = tmp_path / "r.csv"
    p.write_text("u;y\n" + "\n".join(f"{a};{b}" for a, b in zip(u, y)))
    rec = load_record(p, input="u", output="y", fs=200.0)
    assert rec.n == u.size and rec.dt == pytest.approx(0.005)


def test_npz_and_mat(tmp_path, sine):
    from scipy.io import savemat

    t, u, y = sine
    np.savez(tmp_path / "r.npz", u_V=u, y_um=y, fs=200.0, raw=np.zeros((u.size, 3)))
    rec = load_record(tmp_path / "r.npz", input="u_V", output="y_um", output_unit="um")
    assert rec.fs == 200.0 and "fs" in rec.time_source
    savemat(tmp_path / "r.mat", {"u": u[None, :], "y": y[:, None], "fs": 200.0})
    rec = load_record(tmp_path / "r.mat", input="u", output="y")
    np.testing.assert_allclose(rec.y, y)
    assert rec.fs == pytest.approx(200.0)


def test_pi_data_recorder(tmp_path, sine):
    t, u, y = sine
    head = ["# TYPE = 1", "# SEPARATOR = 32", "# DIM = 2", "# SAMPLE_TIME = 0.005", f"# NDATA = {u.size}",
            "# NAME0 = Voltage of axis 1", "# NAME1 = Current Position of axis 1", "# END_HEADER"]
    p = tmp_path / "rec.txt"
    p.write_text("\n".join(head) + "\n" + "\n".join(f"{a:.6f} {b:.6f}" for a, b in zip(u, y)) + "\n")
    tab = read_table(p)
    assert tab.kind == "pi" and tab.names() == ["Voltage of axis 1", "Current Position of axis 1"]
    rec = load_record(p, input="NAME0", output="Current Position of axis 1", output_unit="um")
    assert rec.fs == pytest.approx(200.0)
    np.testing.assert_allclose(rec.u, u, atol=1e-6)
    with pytest.raises(DataError, match="agree|disagree"):
        load_record(p, input="col0", output="col1", fs=100.0)


def test_csv_with_comment_lines_above_its_header(tmp_path, sine):
    """'#' lines above a CSV header are comments (a recorder file's first row holds numbers); a bad row
    is still named by its line in the file"""
    t, u, y = sine
    p = tmp_path / "r.csv"
    rows = "\n".join(f"{float(a)!r};{float(b)!r};{float(c)!r}" for a, b, c in zip(t, u, y))
    p.write_text("# recorded on the bench\n#   by someone\n\nt;u;y\n" + rows + "\n")
    tab = read_table(p)
    assert tab.kind == "csv" and tab.names() == ["t", "u", "y"] and tab.first_line == 5
    rec = load_record(p, input="u", output="y")
    np.testing.assert_array_equal(rec.u, u)
    assert rec.fs == pytest.approx(200.0)
    p.write_text("# recorded on the bench\nt,u,y\n0,1,2\n0.005,abc,2\n")
    with pytest.raises(DataError, match=r"row 2 \(line 4\)"):
        load_record(p, input="u", output="y")


def test_missing_column_lists_found(tmp_path, sine):
    t, u, y = sine
    p = _write_csv(tmp_path / "r.csv", ["t", "volt", "disp"], zip(t, u, y))
    with pytest.raises(DataError) as e:
        load_record(p, input="u_V", output="disp")
    assert "'u_V'" in str(e.value) and "t, volt, disp" in str(e.value)


def test_non_numeric_and_non_finite_rows_are_named(tmp_path, sine):
    t, u, y = sine
    rows = [list(r) for r in zip(t, u, y)]
    rows[16][1] = "abc"
    p = _write_csv(tmp_path / "r.csv", ["t", "u", "y"], rows)
    with pytest.raises(DataError, match=r"'u' is not numeric at row 17 \(line 18\).*'abc'"):
        load_record(p, input="u", output="y")
    rows[16][1] = 1.0
    rows[30][2] = "nan"
    p = _write_csv(tmp_path / "r2.csv", ["t", "u", "y"], rows)
    with pytest.raises(DataError, match=r"'y' has a non-finite sample at row 31 \(line 32\)"):
        load_record(p, input="u", output="y")
    np.savez(tmp_path / "r.npz", u=np.where(np.arange(u.size) == 5, np.inf, u), y=y, fs=200.0)
    with pytest.raises(DataError, match="sample 5"):
        load_record(tmp_path / "r.npz", input="u", output="y")


def test_time_base_errors(tmp_path, sine):
    t, u, y = sine
    t2 = t.copy()
    t2[100:] += 0.005  # a missing sample
    p = _write_csv(tmp_path / "r.csv", ["t", "u", "y"], zip(t2, u, y))
    with pytest.raises(DataError, match="not uniform.*row 101"):
        load_record(p, input="u", output="y")
    p = _write_csv(tmp_path / "ok.csv", ["time", "u", "y"], zip(t, u, y))
    with pytest.raises(DataError, match="disagree"):
        load_record(p, input="u", output="y", fs=250.0)
    assert load_record(p, input="u", output="y", fs=200.0).fs == pytest.approx(200.0)
    p = _write_csv(tmp_path / "nt.csv", ["u", "y"], zip(u, y))
    with pytest.raises(DataError, match="no time base"):
        load_record(p, input="u", output="y")


def test_bad_files(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        load_record(tmp_path / "nope.csv", input="u")
    (tmp_path / "x.npz").write_bytes(b"garbage")
    with pytest.raises(DataError, match="not a readable NPZ"):
        load_record(tmp_path / "x.npz", input="u")
    (tmp_path / "h.csv").write_text("1,2\n3,4\n")
    with pytest.raises(DataError, match="column names"):
        load_record(tmp_path / "h.csv", input="u", fs=1.0)


def test_shorter_than_one_period():
    t = np.arange(150) / 200.0
    u = 1.8 + 1.8 * np.sin(2 * np.pi * t)  # 0.75 of a period
    assert count_cycles(u) < 0.9
    with pytest.raises(DataError, match="shorter than one period"):
        check_cycles(u, 0.005)
    t = np.arange(201) / 200.0
    check_cycles(1.8 + 1.8 * np.sin(2 * np.pi * t), 0.005)  # one full period passes
