"""Each CLI name means one thing: --family names a family (design, sweep, identify), --controller a
CONTROLLER.json, --model a MODEL.json; the units are in the option names. The old spellings still run
as hidden, deprecated aliases that print one line on stderr; giving an old and a new name together, a
bad --axis, or a missing --family exit 2 with one line that names the option."""

import json

import pytest

from piezostage.cli import main


def _run(capsys, *args):
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def _note(err, old, new):
    lines = [ln for ln in err.splitlines() if ln.startswith("deprecated:")]
    assert lines == [f"deprecated: {old} is now {new} (the old spelling still works for now and will be removed)"], err


def test_design_family_and_its_old_name(tmp_path, capsys):
    new, old = tmp_path / "new.json", tmp_path / "old.json"
    rc, _, err = _run(capsys, "design", "twin", "--family", "pid", "--out", new)
    assert rc == 0 and "deprecated" not in err, err
    rc, _, err = _run(capsys, "design", "twin", "--controller", "pid", "--out", old)
    assert rc == 0, err
    _note(err, "--controller", "--family")
    a, b = json.loads(new.read_text()), json.loads(old.read_text())
    assert a["gains"] == b["gains"] and a["meta"]["command"]["family"] == "pid"


@pytest.mark.parametrize("args,needle", [
    (["--family", "pid", "--controller", "pid"], "--controller is the old name of --family: give --family only"),
    ([], "missing option --family"),
    (["--family", "lqg"], "--family must be one of aismc, pid"),
    (["--family", "aismc", "--observer-pole", "4000", "--observer-pole-hz", "4000"],
     "--observer-pole is the old name of --observer-pole-hz"),
])
def test_design_refuses_with_one_line(tmp_path, capsys, args, needle):
    rc, _, err = _run(capsys, "design", "twin", *args, "--out", tmp_path / "c.json")
    assert rc == 2 and needle in err and "Traceback" not in err, err
    assert not (tmp_path / "c.json").exists()


def test_observer_pole_states_its_unit(tmp_path, capsys):
    """--observer-pole-hz 4000 is p_o = 2 pi 4000 rad/s (too fast at 20 kHz: the design says so in rad/s);
    the old --observer-pole reads the same Hz, with a note"""
    errs = {}
    for opt in ("--observer-pole-hz", "--observer-pole"):
        rc, _, errs[opt] = _run(capsys, "design", "twin", "--family", "aismc", opt, "4000", "--out", tmp_path / "c.json")
        assert rc == 2 and "p_o = 25132.7 rad/s at fs = 20000 Hz" in errs[opt], errs[opt]
    assert "deprecated" not in errs["--observer-pole-hz"]
    _note(errs["--observer-pole"], "--observer-pole", "--observer-pole-hz")
    assert errs["--observer-pole"].splitlines()[1:] == errs["--observer-pole-hz"].splitlines()


def test_help_shows_only_the_new_names(capsys):
    rc, out, _ = _run(capsys, "design", "--help")
    assert rc == 0 and "--family" in out and "--observer-pole-hz" in out and "[Hz]" in out
    assert "--controller" not in out and "--observer-pole " not in out
    rc, out, _ = _run(capsys, "identify", "--help")
    assert rc == 0 and "--family" in out and "--model" not in out
    rc, out, _ = _run(capsys, "--help")
    assert rc == 0 and "monte-carlo" in out and "montecarlo" not in out


def test_sweep_family_and_its_old_name(capsys):
    # a bad --grid stops the command right after the family is read: the note, then the grid's error
    rc, _, err = _run(capsys, "sweep", "twin", "--controller", "pid", "--grid", "bogus", "--out", "unused")
    assert rc == 2 and "--grid 'bogus'" in err
    _note(err, "--controller", "--family")
    rc, _, err = _run(capsys, "sweep", "twin", "--family", "pid", "--grid", "bogus", "--out", "unused")
    assert rc == 2 and "--grid 'bogus'" in err and "deprecated" not in err
    rc, _, err = _run(capsys, "sweep", "twin", "--grid", "crossover=10", "--out", "unused")
    assert rc == 2 and "missing option --family" in err


def test_identify_family_and_its_old_name(tmp_path, capsys):
    missing = tmp_path / "missing.csv"
    rc, _, err = _run(capsys, "identify", missing, "--model", "hfm", "--input", "u", "--output", "y",
                      "--out", tmp_path / "m.json")
    assert rc == 2 and "missing.csv" in err
    _note(err, "--model", "--family")
    rc, _, err = _run(capsys, "identify", missing, "--model", "neural-net", "--input", "u", "--output", "y",
                      "--out", tmp_path / "m.json")
    assert rc == 2 and "--family must be one of hfm, bouc-wen, prandtl-ishlinskii, linear or auto; got 'neural-net'" in err
    rc, _, err = _run(capsys, "identify", missing, "--input", "u", "--output", "y", "--out", tmp_path / "m.json")
    assert rc == 2 and "missing option --family" in err


def test_monte_carlo_and_its_old_name(tmp_path, capsys):
    missing = tmp_path / "missing.json"
    for cmd in ("monte-carlo", "montecarlo"):
        rc, _, err = _run(capsys, cmd, "--controller", missing, "--reference", "multi", "--out", tmp_path / "o")
        assert rc == 2 and "missing.json" in err, err
        if cmd == "montecarlo":
            _note(err, "'piezostage montecarlo'", "'piezostage monte-carlo'")
        else:
            assert "deprecated" not in err


@pytest.mark.parametrize("cmd", [["run-twin", "C.json"], ["export-fmu", "twin", "--out", "p.fmu"]])
def test_axis_is_a_choice(capsys, cmd):
    rc, _, err = _run(capsys, *cmd, "--axis", "w")
    assert rc == 2 and "--axis" in err and "'w'" in err and "x" in err and "z" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_device_excitation_old_name(tmp_path, capsys):
    # nothing listens on port 1: the note, then the connection's one-line error
    rc, _, err = _run(capsys, "identify", "--device", "pi://127.0.0.1:1", "--family", "hfm",
                      "--excitation", "seed-multi:scale=2", "--out", tmp_path / "m.json")
    assert rc == 2 and "Traceback" not in err
    _note(err, "--excitation seed-multi", "--excitation paper-multi")


def test_serve_gcs_family_controller_and_old_servo(tmp_path, capsys, monkeypatch, twin):
    """serve-gcs: --family pid (the servo designed for the twin) or --controller C.json; the old
    --servo pid|C.json still runs with one note naming the option it now is"""
    import piezostage as ps
    from piezostage.controllers.serialization import save_controller
    from piezostage.deploy.gcs import GCSServer

    def stop_at_once(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(GCSServer, "serve_forever", stop_at_once)   # start, describe, stop
    c = save_controller(ps.design_pid(twin, fs=10_000.0, kd=0.0, notch=False), tmp_path / "c.json")
    base = ["serve-gcs", "--port", "0", "--lockstep"]
    described = {}
    for args in (["--family", "pid"], ["--controller", c], ["--servo", "pid"], ["--servo", c], []):
        rc, out, err = _run(capsys, *base, *args)
        assert rc == 0 and out.startswith("port ") and "stopped at t =" in err, err
        described[" ".join(map(str, args[:1]))] = next(ln for ln in err.splitlines() if "servo" in ln)
        if args[:1] == ["--servo"]:
            _note(err, "--servo", "--family" if args[1] == "pid" else "--controller")
        else:
            assert "deprecated" not in err, err
    assert "servo PID + feedforward at 20000 Hz" in described["--family"] and described[""] == described["--family"]
    assert "(c.json) at 10000 Hz" in described["--controller"]
    assert "--servo" not in _run(capsys, "serve-gcs", "--help")[1]
    import logging
    assert not logging.getLogger("piezostage.gcs").handlers   # the log went with the server (no stale stderr)


@pytest.mark.parametrize("args,needle", [
    (["--family", "aismc"], "--family must be one of pid; got 'aismc'"),
    (["--controller", "nope.json"], "--controller: no such CONTROLLER.json file 'nope.json'"),
    (["--servo", "nope.json"], "--controller: no such CONTROLLER.json file 'nope.json'"),
    (["--family", "pid", "--controller", "c.json"], "--family and --controller both choose the servo: give one"),
    (["--servo", "pid", "--family", "pid"], "--servo is the old name of --family: give --family only"),
    (["--servo", "c.json", "--controller", "c.json"], "--servo is the old name of --controller: give --controller only"),
    (["--controller", "c.json", "--fs", "20000"], "--fs applies to --family; a designed --controller runs at its own rate"),
])
def test_serve_gcs_servo_refusals(tmp_path, capsys, monkeypatch, args, needle):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.json").write_text("{}")
    rc, _, err = _run(capsys, "serve-gcs", "--port", "0", *args)
    assert rc == 2 and needle in err and "Traceback" not in err, err
