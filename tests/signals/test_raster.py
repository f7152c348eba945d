"""Raster scans: smoothed triangle and staircase with exact derivatives; image-region metrics."""

import math

import numpy as np
import pytest

import piezostage as ps
from piezostage.errors import ParameterError
from piezostage.signals import ScanTriangle, Staircase, image_mask, raster_metrics


def _num(sig, t, h=1e-8):
    return (sig(t + h) - sig(t - h)) / (2 * h), (sig.derivative(t + h, 1) - sig.derivative(t - h, 1)) / (2 * h)


@pytest.mark.parametrize("slow", ["staircase", "ramp"])
@pytest.mark.parametrize("turnaround", [0.05, 0.15, 1.0])
def test_exact_derivatives_and_continuity(slow, turnaround):
    ras = ps.raster_reference(50.0, range=30e-6, lines=8, slow=slow, turnaround=turnaround)
    t = np.linspace(1.3e-5, 2 * ras.frame_period - 1.7e-5, 40001)
    for sig in (ras.fast, ras.slow):
        s, sd, sdd = sig.evaluate(t)
        nd, ndd = _num(sig, t)
        np.testing.assert_allclose(sd, nd, atol=1e-6 * np.max(np.abs(sd)))
        np.testing.assert_allclose(sdd, ndd, atol=2e-4 * max(np.max(np.abs(sdd)), 1e-12))
        # position and velocity continuous: no jump between neighbouring samples beyond the slope
        dt = t[1] - t[0]
        assert np.max(np.abs(np.diff(s))) <= 1.01 * np.max(np.abs(sd)) * dt
        assert np.max(np.abs(np.diff(sd))) <= 1.01 * np.max(np.abs(sdd)) * dt + 1e-18


def test_triangle_range_start_symmetry_and_speed():
    tri = ScanTriangle(low=5e-6, high=35e-6, frequency=50.0, turnaround=0.2)
    s, sd, sdd = tri.evaluate(np.array([0.0, 0.01, 0.02]))
    np.testing.assert_allclose(s, [5e-6, 35e-6, 5e-6], rtol=0, atol=1e-15)
    np.testing.assert_allclose(sd, 0.0, atol=1e-12)
    t = np.linspace(0, 0.02, 4001)
    v = tri(t)
    assert v.min() >= 5e-6 - 1e-15 and v.max() <= 35e-6 + 1e-15
    np.testing.assert_allclose(tri(0.02 - t), v, atol=1e-15)              # r(T - t) = r(t)
    # the straight segment: constant speed, and the range equals speed x (line + 2 turn / pi)
    half = 0.01
    tt = 0.2 * half
    mid = (t > tt / 2 + 1e-6) & (t < half - tt / 2 - 1e-6)
    np.testing.assert_allclose(tri.derivative(t[mid]), tri.speed)
    assert tri.speed * (half - tt + 2 * tt / math.pi) == pytest.approx(30e-6)
    # the largest acceleration is at the turning point: v pi / T_turn
    assert np.max(np.abs(tri.derivative(t, 2))) == pytest.approx(tri.speed * math.pi / tt, rel=1e-4)


def test_staircase_levels_up_then_down():
    st = Staircase(low=0.0, high=7e-6, levels=8, step_period=0.02, rise=1e-3)
    centres = (np.arange(16) + 0.5) * 0.02
    np.testing.assert_allclose(st(centres) * 1e6, [0, 1, 2, 3, 4, 5, 6, 7, 7, 6, 5, 4, 3, 2, 1, 0], atol=1e-9)
    np.testing.assert_allclose(st(centres + st.period) * 1e6, st(centres) * 1e6, atol=1e-9)
    assert st.period == pytest.approx(0.32)


def test_ramp_moves_once_per_frame():
    ras = ps.raster_reference(20.0, lines=16, slow="ramp", range=10e-6, offset=0.0)
    assert ras.slow(0.0) == pytest.approx(0.0, abs=1e-15)
    assert ras.slow(ras.frame_period / 2) == pytest.approx(10e-6)
    assert ras.frame_period == pytest.approx(2 * 16 / 20.0)
    assert set(ras.axes()) == {"x", "y"}


def test_image_mask_is_the_central_share_of_each_half_line():
    N = 400
    t = np.arange(N) / (N * 50.0)
    m = image_mask(t, line_rate=50.0, image=0.8)
    assert m.sum() == pytest.approx(0.8 * N, abs=2)
    assert not m[0] and not m[N // 2] and m[N // 4] and m[3 * N // 4]
    assert image_mask(t, line_rate=50.0, image=0.5).sum() == pytest.approx(0.5 * N, abs=2)


def _scan(fs=20e3, lines=6):
    ras = ps.raster_reference(50.0, range=30e-6, lines=lines)
    t = np.arange(int(lines * fs / 50.0)) / fs
    return ras, t, ras.fast(t)


def test_metrics_of_known_errors():
    ras, t, r = _scan()
    m = ras.metrics(t, r)
    assert m["e_rms_nm"] == 0.0 and m["line_dev_rms_nm"] == 0.0 and m["trace_retrace_rms_nm"] < 1e-6
    assert m["range_um"] == pytest.approx(30.0, rel=0.02) and m["lines"] == 6 and m["samples_per_line"] == 400
    # a constant offset: the same error everywhere, no line-to-line change, no trace/retrace mismatch
    m = ras.metrics(t, r + 3e-9)
    assert m["e_rms_nm"] == pytest.approx(3.0) and m["line_dev_rms_nm"] < 1e-9 and m["trace_retrace_rms_nm"] < 1e-9
    assert m["e_rms_permille"] == pytest.approx(3e-9 / (m["range_um"] * 1e-6) * 1e3)
    # a lag: x(t) = r(t - d) trails on the trace and on the retrace in opposite directions
    d = 1e-4
    m = ras.metrics(t, ras.fast(t - d))
    assert m["trace_retrace_rms_nm"] == pytest.approx(2 * ras.fast.speed * d * 1e9, rel=1e-3)
    # line-to-line: every other line shifted by +-2 nm
    line = (np.floor(t * 50.0) % 2) * 2 - 1
    m = ras.metrics(t, r + 2e-9 * line)
    assert m["line_dev_rms_nm"] == pytest.approx(2.0)
    # errors outside the image region are not counted
    out = ~image_mask(t, line_rate=50.0)
    m = ras.metrics(t, r + np.where(out, 1e-6, 0.0))
    assert m["e_rms_nm"] == 0.0


def test_metrics_windows_and_bad_input():
    ras, t, r = _scan()
    e = np.where(t < 0.04, 5e-9, 0.0)
    assert ras.metrics(t, r + e, t_start=0.04)["e_rms_nm"] == 0.0
    assert ras.metrics(t, r + e, t_start=0.035)["lines"] == 4          # whole lines from t = 0.04 on
    assert raster_metrics(t[100:], r[100:], r[100:] + e[100:], line_rate=50.0)["lines"] == 5
    with pytest.raises(ParameterError, match="whole number"):
        raster_metrics(t, r, r, line_rate=47.0)
    with pytest.raises(ParameterError, match="no whole line"):
        raster_metrics(t[:300], r[:300], r[:300], line_rate=50.0)
    with pytest.raises(ParameterError, match="samples like t"):
        raster_metrics(t, r[:-1], r, line_rate=50.0)
    with pytest.raises(ParameterError, match="line_rate"):
        ps.raster_reference(500.0)
    with pytest.raises(ParameterError, match="slow"):
        ps.raster_reference(50.0, slow="zigzag")
    with pytest.raises(ParameterError, match="turnaround"):
        ps.raster_reference(50.0, turnaround=0.0)


def test_text_spelling():
    from piezostage.signals import raster_from_spec

    ras = raster_from_spec("raster:50,range=20,lines=32,slow=ramp,offset=2")
    assert ras.line_rate == 50.0 and ras.lines == 32 and isinstance(ras.slow, ScanTriangle)
    assert ras.fast.low == pytest.approx(2e-6) and ras.fast.high == pytest.approx(22e-6)
    assert raster_from_spec("raster:100").fast.high == pytest.approx(35e-6)
    for bad, msg in (("raster", "spelled"), ("raster:x", "line rate"), ("raster:50,foo=1", "unknown item"),
                     ("raster:50,lines=3.5", "lines must be"), ("raster:50,slow=zig", "slow")):
        with pytest.raises(ParameterError, match=msg):
            raster_from_spec(bad)


def test_cli_reference_spelling():
    import typer

    from piezostage._cli.simulate import parse_reference

    ref = parse_reference("raster:50,range=20")
    assert isinstance(ref, ScanTriangle) and ref.high - ref.low == pytest.approx(20e-6)
    with pytest.raises(typer.Exit):
        parse_reference("raster:50,lines=x")
