"""io.folder_lock: one writer per output folder; the lock goes with its process (no stale lock after a
kill); the temporary files of an interrupted write are cleared by the next holder."""

import os
import signal
import time

import pytest

from piezostage import io as pio
from piezostage.cli import main
from runenv import hold_folder


def test_a_second_process_is_refused_naming_the_folder_and_the_holder(tmp_path):
    out = tmp_path / "study"
    p = hold_folder(out)
    try:
        with pytest.raises(pio.FolderBusyError) as e:
            with pio.folder_lock(out):
                pass
        assert str(out) in str(e.value) and f"pid {p.pid}" in str(e.value)
    finally:
        p.stdin.close()
        p.wait(timeout=120)
    with pio.folder_lock(out):  # released when the holder ends
        pass


def test_a_killed_holder_leaves_no_stale_lock_and_its_temporary_files_are_cleared(tmp_path):
    out = tmp_path / "study"
    p = hold_folder(out)
    (out / "chunks").mkdir()
    leftovers = [out / ".metrics.json.abc123.tmp", out / "chunks" / ".p0000_d0-1.npz.x.tmp", out / ".write-probe.q"]
    for f in leftovers:
        f.write_bytes(b"half")
    (out / "keep.json").write_text("{}")
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=120)
    with pio.folder_lock(out, subfolders=("chunks",)) as held:
        assert held == out
        assert not any(f.exists() for f in leftovers) and (out / "keep.json").read_text() == "{}"
        with pio.folder_lock(out):  # nested in the same process: shared, not refused
            pass


def test_a_live_write_keeps_its_temporary_file_when_another_run_takes_the_folder(tmp_path):
    """the lock-time clean-up removes only abandoned temporary files: a single-file write in progress
    (another process, its temporary file marked in use as atomic_write_bytes marks it) keeps its file"""
    import subprocess
    import sys

    from runenv import python_env

    out = tmp_path / "study"
    out.mkdir()
    live = out / ".MODEL.json.live.tmp"
    code = ("import os, sys\nfrom piezostage import io\n"
            f"fd = os.open({str(live)!r}, os.O_RDWR | os.O_CREAT)\nio._mark_in_use(fd)\n"
            "os.write(fd, b'half')\nprint('writing', flush=True)\nsys.stdin.read()\n")
    writer = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True, env=python_env())
    try:
        assert writer.stdout.readline().strip() == "writing"
        (out / ".old.json.dead.tmp").write_bytes(b"half")       # an interrupted write's leftover
        with pio.folder_lock(out):
            assert live.read_bytes() == b"half" and not (out / ".old.json.dead.tmp").exists()
    finally:
        writer.stdin.close()
        writer.wait(timeout=120)
    with pio.folder_lock(out):                                   # the writer died without renaming it
        assert not live.exists()


def test_atomic_writes_still_replace_and_leave_nothing(tmp_path):
    target = tmp_path / "a.json"
    for text in ("{}", '{"a": 1}'):                              # new file, then over an existing one
        pio.atomic_write_bytes(target, text.encode())
        assert target.read_text() == text
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_a_forked_child_does_not_keep_the_lock(tmp_path):
    out = tmp_path / "study"
    with pio.folder_lock(out):
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child outlives the parent's lock; it must not hold the folder
            os.close(r)
            os.write(w, b"x")
            time.sleep(30)
            os._exit(0)
        os.close(w)
        assert os.read(r, 1) == b"x"
        os.close(r)
    try:
        with pio.folder_lock(out):  # the parent let go; the sleeping child does not hold it
            pass
    finally:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)


def test_a_busy_folder_is_a_one_line_cli_error_and_stays_untouched(tmp_path, capsys, twin):
    import piezostage as ps

    out = tmp_path / "study"
    ctrl = ps.save_controller(ps.PID(ps.design_pid(twin, fs=10_000.0)), tmp_path / "c.json")
    p = hold_folder(out)
    try:
        rc = main(["monte-carlo", "--controller", str(ctrl), "--reference", "multi", "--draws", "2",
                   "--duration", "0.02", "--out", str(out), "--quiet", "--no-figure"])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and "in use by another piezostage run" in err[0] and str(out) in err[0]
        assert sorted(f.name for f in out.iterdir()) == [pio.LOCK_NAME]
    finally:
        p.stdin.close()
        p.wait(timeout=120)


@pytest.fixture(scope="module")
def busy_inputs(tmp_path_factory):
    """a controller file and a short twin record (the inputs of the commands below)"""
    import piezostage as ps

    folder = tmp_path_factory.mktemp("inputs")
    twin = ps.digital_twin()
    ctrl = ps.save_controller(ps.PID(ps.design_pid(twin, fs=10_000.0)), folder / "c.json")
    res = ps.simulate(twin, excitation=ps.Sines(2.5, [-2.0], [50.0], [0.0]), duration=0.1, fs=10_000.0, seed=1)
    rec = folder / "rec.csv"
    res.to_csv(rec)
    return {"ctrl": str(ctrl), "rec": str(rec)}


#: every command that writes several files into its --out folder (monte-carlo: the test above)
FOLDER_COMMANDS = {
    "simulate": lambda i: ["simulate", "--excitation", "paper-sine", "--duration", "0.01", "--no-figure", "--quiet"],
    "frf": lambda i: ["frf", i["rec"], "--input", "u_V", "--output", "y_um"],
    "analyze": lambda i: ["analyze", i["ctrl"], "twin", "--no-measure", "--quiet"],
    "learn": lambda i: ["learn", "twin", "--controller", i["ctrl"], "--reference", "sine:20", "--trials", "1",
                        "--quiet"],
    "export-c": lambda i: ["export-c", i["ctrl"]],
    "sweep": lambda i: ["sweep", "twin", "--family", "pid", "--fs", "10000", "--reference", "sine:10", "--duration",
                        "0.02", "--grid", "crossover=40", "--quiet"],
    "reproduce": lambda i: ["reproduce", "--quick", "--quiet"],
}


@pytest.mark.parametrize("command", sorted(FOLDER_COMMANDS))
def test_every_folder_writer_refuses_a_held_folder_and_leaves_it_alone(command, busy_inputs, tmp_path, capsys):
    """two runs on one --out at once: the second refuses with one line, the folder is never a mix"""
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("the other run's\n")
    p = hold_folder(out)
    try:
        rc = main([*FOLDER_COMMANDS[command](busy_inputs), "--out", str(out)])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1, err
        assert "in use by another piezostage run" in err[0] and f"pid {p.pid}" in err[0] and str(out) in err[0]
        assert sorted(f.name for f in out.iterdir()) == [pio.LOCK_NAME, "keep.txt"]
        assert (out / "keep.txt").read_text() == "the other run's\n"
    finally:
        p.stdin.close()
        p.wait(timeout=120)


def test_a_command_lets_its_folder_go_when_it_ends(busy_inputs, tmp_path):
    out = tmp_path / "out"
    assert main([*FOLDER_COMMANDS["simulate"](busy_inputs), "--out", str(out)]) == 0
    assert (out / "simulation.csv").is_file()
    p = hold_folder(out)   # another process takes the folder at once: this one no longer holds it
    p.stdin.close()
    p.wait(timeout=120)
    assert main(["simulate", "--excitation", "paper-sine", "--duration", "-1", "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()   # a refused argument leaves no folder behind
