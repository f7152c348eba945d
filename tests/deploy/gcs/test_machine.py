"""The virtual controller's semantics, command by command, without a network (a Session per test)."""

from __future__ import annotations

import numpy as np
import pytest

from piezostage.deploy.gcs import Session, VirtualController
from piezostage.deploy.gcs.commands import line_segment
from piezostage.deploy.gcs.errors import GCSFault
from piezostage.errors import SimulationError

FS = 20_000.0


def gcs(session: Session, text: str) -> str | None:
    """run one command line; a streamed answer (DRR?) is joined"""
    kind = "char" if text.startswith("#") else "line"
    ans = session.handle(kind, text)
    if ans is None or isinstance(ans, str):
        return ans
    try:
        return b"".join(ans).decode("latin-1")
    except GCSFault as exc:
        session.error = exc.code
        return None


def err(s: Session) -> int:
    return int(gcs(s, "ERR?"))


def values(answer: str) -> dict:
    return {ln.split("=")[0].strip(): ln.split("=")[1].split() for ln in answer.strip().splitlines()}


def drr(s: Session, n: int, tables="1 2 3", first: int = 1) -> tuple[dict, np.ndarray]:
    text = gcs(s, f"DRR? {first} {n} {tables}")
    assert err(s) == 0, text[:200] if text else text
    head, _, body = text.partition("# END_HEADER \n")
    meta = {ln.lstrip("# ").split(" = ")[0]: ln.split(" = ")[1].strip() for ln in head.splitlines() if " = " in ln}
    return meta, np.array([[float(v) for v in row.split()] for row in body.strip().splitlines()])


def test_power_on_state_and_identification(fresh):
    s = Session(fresh)
    assert gcs(s, "*IDN?").count(",") == 3
    assert gcs(s, "SAI?") == "1 \n2 \n3\n"
    assert values(gcs(s, "SVO?")) == {"1": ["0"], "2": ["0"], "3": ["0"]}
    pos = values(gcs(s, "POS?"))
    assert all(abs(float(v[0])) < 0.05 for v in pos.values())   # at rest: the reading is sensor noise
    assert float(gcs(s, "SPA? 1 0x0E000200").split("=")[1]) == 1 / FS
    assert gcs(s, "HLP?").splitlines()[-1] == "end of help"
    assert err(s) == 0


@pytest.mark.parametrize("line, code", [
    ("FOO 1 2", 2), ("MOV 1", 1), ("MOV 4 10", 15), ("MOV 1 abc", 25), ("MOV 1 nan", 25),
    ("MOV 1 10", 5),            # servo off
    ("SVA 1 9.9", 66),          # above u_max
    ("WGO 1 1", 75),            # no wave table selected
    ("WSL 1 9", 17), ("DRC 1 1 99", 58), ("DRC 1 7 2", 59), ("DRC 9 1 2", 57),
    ("SPA 1 0x0E000200 1e-4", 64), ("SPA? 1 0x12345678", 54),
    ("DRR? 1 10 1", 77),        # nothing recorded yet
    ("STP", 10), ("WAV 1 X SIN_P 100 1 0 100 0 50", 17), ("WAV 1 & PNT 5 1 1.0", 17),
])
def test_errors_carry_pi_numbers(fresh, line, code):
    s = Session(fresh)
    ans = gcs(s, line)
    assert ans in (None, "\n")          # a failed query answers an empty line, a command nothing
    assert err(s) == code
    assert err(s) == 0                  # ERR? clears it


def test_servo_on_move_and_on_target(fresh):
    s = Session(fresh)
    gcs(s, "SVO 1 1")
    assert err(s) == 0
    k0 = fresh.k
    gcs(s, "MOV 1 25")
    assert values(gcs(s, "ONT? 1")) == {"1": ["1"]}    # lockstep: ONT? runs the clock until settled
    assert fresh.k > k0
    assert abs(float(values(gcs(s, "POS? 1"))["1"][0]) - 25.0) <= fresh.on_target_tolerance[0]
    assert values(gcs(s, "MOV? 1")) == {"1": ["25.0"]}
    gcs(s, "MOV 1 500")
    assert err(s) == 7
    gcs(s, "SVA 1 1.0")
    assert err(s) == 79
    gcs(s, "SVO 1 0")                                  # bumpless: the open-loop value is the last voltage
    v = float(values(gcs(s, "SVA? 1"))["1"][0])
    assert 0.5 < v < 7.5 and abs(v - float(values(gcs(s, "VOL? 1"))["1"][0])) < 1e-12


def _upload(s, table, points):
    pts = " ".join(repr(float(p)) for p in points)
    gcs(s, f"WAV {table} X PNT 1 {len(points)} {pts}")
    assert err(s) == 0


def test_generator_cycles_rate_and_hold(fresh):
    s = Session(fresh)
    tbl = np.linspace(10.0, 20.0, 50)
    _upload(s, 1, tbl)
    for line in ("SVO 1 1", "MOV 1 10", "WSL 1 1", "WGC 1 2", "WTR 1 3 0", "DRC 1 1 1", "RTR 1", "DRT 0 0 0"):
        gcs(s, line)
        assert err(s) == 0, line
    gcs(s, "MOV 1 12")
    assert err(s) == 0
    k_start = fresh.k
    gcs(s, "WGO 1 1")
    gcs(s, "MOV 1 12")
    assert err(s) == 73                          # no move while the generator drives the axis
    assert gcs(s, "#9") == "0\n"                # lockstep: #9 runs the clock until the generator ends
    assert fresh.k == k_start + 2 * 50 * 3      # ... exactly at its last cycle
    assert values(gcs(s, "WGN? 1")) == {"1": ["2"]}
    _, rec = drr(s, 2 * 50 * 3 + 20, "1")
    # the servo's target: each point held 3 cycles, two cycles, then the last point held
    expect = np.concatenate([np.repeat(tbl, 3), np.repeat(tbl, 3)])
    np.testing.assert_array_equal(rec[:300, 0], expect)
    np.testing.assert_array_equal(rec[300:, 0], tbl[-1])
    assert float(values(gcs(s, "MOV? 1"))["1"][0]) == tbl[-1]


@pytest.mark.parametrize("stop", ["STP", "#24"])
def test_stop_halts_generators_and_moves(fresh, stop):
    """STP / #24: every wave generator stops, a servo axis holds its reading (a move in progress
    ends where the stage is), error 10; the servo stays on; TNR? the record tables DRC accepts"""
    s = Session(fresh)
    _upload(s, 1, np.linspace(10.0, 20.0, 50))
    for line in ("SVO 1 1 2 1", "MOV 1 10", "ONT? 1", "WSL 1 1", "WGC 1 0", "WGO 1 1"):
        gcs(s, line)
        assert err(s) == 0, line
    assert gcs(s, "#9") == "1\n" and fresh.generators[0].running          # WGC 0: plays until stopped
    gcs(s, "MOV 2 30")
    with fresh.lock:
        fresh.advance(20)                               # 1 ms: on its way to 30 um
    y2 = float(values(gcs(s, "POS? 2"))["2"][0])
    assert 0.5 < y2 < 25.0
    gcs(s, stop)
    assert err(s) == 10 and err(s) == 0
    assert gcs(s, "#9") == "0\n" and not fresh.generators[0].running
    assert values(gcs(s, "SVO? 1 2")) == {"1": ["1"], "2": ["1"]}
    assert float(values(gcs(s, "MOV? 2"))["2"][0]) == pytest.approx(y2, abs=0.05)   # not 30: the move ended
    assert gcs(s, "TNR?") == "8\n"
    gcs(s, "DRC 8 1 2")
    assert err(s) == 0
    gcs(s, "DRC 9 1 2")
    assert err(s) == 57


def test_recorder_rate_and_triggers(fresh):
    s = Session(fresh)
    seq = ["SVO 1 1", "DRC 1 1 1 2 1 2", "DRT 0 1 0"]
    for line in seq + ["RTR 1", "MOV 1 20"]:
        gcs(s, line)
    gcs(s, "ONT? 1")
    _, full = drr(s, 400, "1 2")
    fresh.reboot()
    for line in seq + ["RTR 4", "MOV 1 20"]:
        gcs(s, line)
    gcs(s, "ONT? 1")
    meta, sub = drr(s, 100, "1 2")
    assert float(meta["SAMPLE_TIME"]) == 4 / FS
    np.testing.assert_array_equal(sub, full[::4])     # same commands, same cycles: every 4th point
    assert full[0, 0] == 20.0                          # trigger 1: the MOV started the recording
    # trigger 4: immediately; trigger 2: the next command
    gcs(s, "DRT 0 4 0")
    n0 = fresh.k
    assert values(gcs(s, "DRL? 1"))["1"] != ["0"] and fresh.recorder.k_start == n0
    gcs(s, "DRT 0 2 0")
    assert not fresh.recorder.active
    gcs(s, "MOV 1 21")
    assert fresh.recorder.active and fresh.recorder.trigger == 0


def test_block_and_cycle_by_cycle_paths_agree(pid_gains):
    """the compiled block call and the cycle-by-cycle path give the same numbers, open and closed loop"""
    script = ["SVA 1 2.0", "SVA 2 1.0", "DRC 1 1 2 2 1 7 3 2 2 4 2 7 5 1 1", "DRT 0 4 0", "#9",
              "SVO 1 1 2 1 3 1", "MOV 1 12 2 8 3 5", "ONT?", "MOV 1 30", "ONT?"]
    out = []
    for by_cycle in (False, True):
        vc = VirtualController(servo=pid_gains, lockstep=True, seed=5)
        vc.cycle_by_cycle = by_cycle
        s = Session(vc)
        for line in script:
            gcs(s, line)
            assert err(s) == 0, line
        n = vc.recorder.n
        out.append((vc.k, drr(s, n, "1 2 3 4 5")[1]))
    assert out[0][0] == out[1][0]
    np.testing.assert_array_equal(out[0][1], out[1][1])


def test_twin_failure_switches_servo_off_and_reports_555(fresh, monkeypatch):
    s, other = Session(fresh), Session(fresh)
    gcs(s, "SVO 1 1 2 1 3 1")                            # all closed loop: one compiled call per block

    def boom(*a, **k):
        raise SimulationError("the plant diverged")

    monkeypatch.setattr(fresh.twin, "run", boom)
    gcs(s, "MOV 1 10")
    gcs(s, "ONT? 1")
    monkeypatch.undo()
    assert not fresh.servo.any() and fresh.failures >= 1
    assert err(s) == 555 and err(other) == 555          # every connection hears of it once
    assert err(s) == 0
    assert gcs(s, "SVO? 1") == "1=0\n"                  # and the controller goes on


def test_line_segment():
    seg = line_segment(200, 10.0, 2.0, 100, 50, 20)
    assert seg.shape == (200,)
    np.testing.assert_array_equal(seg[:51], 2.0)
    np.testing.assert_array_equal(seg[149:], 12.0)
    assert np.all(np.diff(seg) >= 0)
    d = np.diff(seg[50:150])
    assert d[0] < 0.05 * d.max() and d[-1] < 0.05 * d.max()    # speeds up and slows down smoothly
    assert np.ptp(d[30:70]) < 1e-12                               # constant speed in the middle
    with pytest.raises(GCSFault):
        line_segment(100, 1.0, 0.0, 90, 20, 0)                    # the line does not fit the segment


def test_every_command_is_documented():
    import re
    from pathlib import Path

    from piezostage.deploy.gcs import COMMANDS

    doc = (Path(__file__).resolve().parents[3] / "docs" / "gcs.md").read_text(encoding="utf-8")
    table = doc[doc.index("### Commands"):doc.index("Parameters:")]
    documented = set(re.findall(r"`([*#A-Z0-9]+\??)", table))
    assert set(COMMANDS) - documented == set()
