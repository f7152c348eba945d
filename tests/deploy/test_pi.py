"""PIPython, unchanged, against the virtual GCS controller; the trial interface ps.deploy.pi.

Equality with the twin: the virtual controller advances the simulator's own compiled loop with
the same servo kernels and the same sensor-noise stream, so a record equals ``simulate()`` of the
same input sequence exactly. The positions travel in um as shortest round-trip decimal text and are
compared in um (the same ``* 1e6`` on both sides), so the tests assert bitwise equality; the only
rounding is PIPython's own: it writes the wave points it sends with 12 significant digits, and the
reconstructions below use the values the controller received (within 1e-11 of the signal's).
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

import piezostage as ps
from piezostage.controllers.serialization import controller_from_gains
from piezostage.deploy import pi
from piezostage.deploy.gcs import GCSServer
from piezostage.errors import ParameterError

pipython = pytest.importorskip("pipython")
from pipython import GCSDevice  # noqa: E402
from pipython.pidevice.gcs2.gcs2datarectools import GCS2Datarecorder  # noqa: E402
from pipython.pidevice.interfaces.pisocket import PISocket  # noqa: E402
from pipython.pitools import pitools  # noqa: E402

FS = 20_000.0
SLOW = 600.0    # [s] the bridge's time-out as a safety net only: the lockstep twin runs slower than real
                # time on a loaded machine, and the tests assert on behaviour, never on wall time
AXES3 = ("x", "y", "z")


def _commands(vc) -> list[tuple[int, str]]:
    return list(vc.log)


def test_pipython_identity_servo_move_wave_record(server, fresh, pid_gains, twin):
    """the real PIPython client: identity, servo on, move, wave table (points and a LIN segment),
    a recorded trial read back; the record equals simulate() of the same commands"""
    dev = GCSDevice(gateway=PISocket("127.0.0.1", server.port))
    try:
        assert dev.qIDN().startswith("piezostage") and type(dev.gcsdevice).__name__ == "GCS2Device"
        assert dev.axes == ["1", "2", "3"] and dev.HasWGO() and dev.HasqDRR() and dev.HasIsGeneratorRunning()
        dev.SVO(["1", "2", "3"], [True, True, True])
        dev.MOV({"1": 15.0, "2": 10.0, "3": 12.5})
        pitools.waitontarget(dev, ["1", "2", "3"])
        assert all(dev.qONT().values())
        # wave table 1: one period of the multi-frequency reference [um], uploaded in bunches
        n = 5000
        wave = ps.multi_reference(amplitude=2.5e-6, bias=15e-6 - 2.5e-6 * 1.2)(np.arange(n) / FS) * 1e6
        pitools.writewavepoints(dev, 1, list(wave), bunchsize=700)
        assert dev.qWAV(1, 1)[1][1] == n
        dev.WAV_LIN(2, 0, 200, "X", 20, 5.0, 10.0, 400)          # and a segment on table 2
        assert dev.qWAV(2, 1)[2][1] == 400
        dev.WSL(1, 1)
        dev.WGC(1, 2)
        dev.DRC([1, 2, 3], ["1", "1", "1"], [1, 2, 7])
        dev.RTR(1)
        dev.DRT(0, 0, "0")
        dev.WGO(1, 1)
        pitools.waitonwavegen(dev, 1)
        header = dev.qDRR([1, 2, 3], 1, 2 * n)
        while dev.bufstate is not True:
            time.sleep(0.01)
        target, actual, volts = (np.asarray(c) for c in dev.bufdata)
        assert float(header["SAMPLE_TIME"]) == 1 / FS and header["NDATA"] == 2 * n
        assert dev.qERR() == 0
        # PIPython's own data recorder helper reads our servo time and capacity
        drec = GCS2Datarecorder(dev)
        assert drec.servotime == 1 / FS and drec.maxnumvalues == fresh.record_points
    finally:
        pi.close_device(dev)

    log = _commands(fresh)
    k_wgo = next(k for k, c in log if c == "WGO 1 1")
    assert all(k == 0 for k, c in log if c.startswith(("SVO", "MOV")))   # lockstep: no time before ONT?
    np.testing.assert_array_equal(target, np.tile(fresh.tables[0], 2))   # what the controller received
    # the same commands on the twin: servos on at cycle 0, the MOV targets until WGO, then two cycles
    k_end = k_wgo + 2 * n
    r = np.empty((k_end, 3))
    r[:, 1], r[:, 2] = 10.0e-6, 12.5e-6
    r[:k_wgo, 0] = 15.0e-6
    r[k_wgo:, 0] = target * 1e-6
    sim = ps.simulate(twin, duration=k_end / FS, fs=FS, axis=AXES3, seed=0,
                      controller={a: controller_from_gains(pid_gains) for a in AXES3},
                      reference={a: r[:, i] for i, a in enumerate(AXES3)})
    np.testing.assert_array_equal(actual, sim.y[k_wgo:, 0] * 1e6)
    np.testing.assert_array_equal(volts, sim.u[k_wgo:, 0])


def test_open_loop_trial_is_the_twin_record(server, fresh, twin):
    """PIStage.run_trial of the paper's excitation == simulate() of that excitation from rest"""
    with pi.PIStage(f"pi://127.0.0.1:{server.port}", axis="1", timeout=SLOW) as stage:
        assert stage.fs == FS and "piezostage" in stage.identity
        sig, dur = pi.excitation_signal("paper-multi")
        trial = stage.run_trial(sig, duration=dur)
    assert not fresh.generators[0].running and not trial.closed_loop and trial.n == int(dur * FS)
    table = fresh.tables[0]                  # the wave points as the controller received them (12 digits)
    np.testing.assert_allclose(table, sig(np.arange(trial.n) / FS), rtol=1e-11, atol=1e-15)
    sim = ps.simulate(twin, duration=dur, fs=FS, axis=AXES3, seed=0, excitation={"x": table, "y": 0.0, "z": 0.0})
    # the controller sends um, the trial converts back to m: the same two roundings on both sides
    np.testing.assert_array_equal(trial.y, sim.y[:, 0] * 1e6 * 1e-6)
    np.testing.assert_allclose(trial.y, sim.y[:, 0], rtol=4.5e-16, atol=0)    # i.e. within 2 ulp of the twin's
    np.testing.assert_array_equal(trial.u, sim.u[:, 0])
    np.testing.assert_array_equal(trial.command, sig(np.arange(trial.n) / FS))
    np.testing.assert_array_equal(trial.t, sim.t)


def test_closed_loop_trials_for_learning(server, fresh):
    """run_trial(signal) -> record, as the learning feedforward will call it: a reference in m
    (Signal or one period of samples), played for several cycles under the controller's servo"""
    with pi.PIStage(f"pi://127.0.0.1:{server.port}", axis="2", cycles=3, timeout=SLOW) as stage:
        ref = ps.multi_reference(amplitude=2e-6, bias=12e-6)
        trial = stage.run_trial(ref)                         # period 0.25 s from the signal, 3 cycles
        assert trial.closed_loop and trial.cycles == 3 and trial.n == 3 * 5000 and trial.axis == "2"
        np.testing.assert_allclose(trial.r, trial.command, rtol=1e-11, atol=0)   # PIPython's 12 digits
        e = trial.error
        assert np.sqrt(np.mean(e[-5000:] ** 2)) < np.sqrt(np.mean(e[:500] ** 2))   # settled after the start
        # a learned reference is an array of samples at the servo rate
        period = ref(np.arange(5000) / FS) + 0.3e-6 * np.sin(2 * np.pi * np.arange(5000) / 5000)
        trial2 = stage.run_trial(period, unit="m", cycles=2)
        assert trial2.n == 10000
        np.testing.assert_allclose(trial2.r, np.tile(period, 2), rtol=1e-11)
        one = stage.run_trial(period, unit="m", cycles=1, lead_in=0.01)  # lead-in held, then dropped
        assert one.n == 5000 and one.r[0] == pytest.approx(period[0], rel=1e-11)
        with pytest.raises(ParameterError, match="unit"):
            stage.run_trial(period)
        with pytest.raises(ParameterError, match="lead_in"):
            stage.run_trial(period, unit="m", cycles=2, lead_in=0.01)
    assert not any(g.running for g in fresh.generators)


def test_trial_record_file_reads_back(server, fresh, tmp_path):
    from piezostage.identification import load_record

    with pi.PIStage(f"pi://127.0.0.1:{server.port}", timeout=SLOW) as stage:
        trial = stage.run_trial(ps.paper_sine(), duration=0.05)
    path = trial.save(tmp_path / "trial.txt")
    rec = load_record(path, input="u_V", output="y_um", output_unit="um")
    direct = trial.to_record()
    np.testing.assert_array_equal(rec.u, direct.u)
    np.testing.assert_array_equal(rec.y, direct.y)
    assert rec.dt == direct.dt == 1 / FS


def test_controller_errors_become_piezostage_errors(server, fresh):
    url = f"pi://127.0.0.1:{server.port}"
    with pi.PIStage(url, timeout=SLOW) as stage:
        with pytest.raises(pi.PIError, match="GCS error 5") as exc:
            stage.move(10e-6)                                  # servo off
        assert exc.value.code == 5 and exc.value.command.startswith("MOV")
        stage.servo(True)
        with pytest.raises(pi.PIError) as exc:
            stage.move(1e-3)                                   # 1 mm: beyond the travel
        assert exc.value.code == 7
        stage.check_error()                                    # PIPython read and cleared it
    with pytest.raises(pi.PIError, match="no axis 'Z'"):
        pi.PIStage(url, axis="Z")
    with pytest.raises(ParameterError, match="pi://HOST"):
        pi.PIStage("tcp://127.0.0.1:1")


def test_no_answer_is_a_timeout_and_a_closed_connection_is_lost(server):
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(4)
    silent.settimeout(0.1)
    conns, done = [], threading.Event()

    def accept():
        while not done.is_set():
            try:
                conns.append(silent.accept()[0])   # accept, read nothing, answer nothing
            except TimeoutError:
                continue
            except OSError:
                return

    acceptor = threading.Thread(target=accept, daemon=True)
    acceptor.start()
    t0 = time.monotonic()
    with pytest.raises(pi.PITimeoutError, match="no answer"):
        pi.PIStage(f"pi://127.0.0.1:{silent.getsockname()[1]}", timeout=0.3)
    assert time.monotonic() - t0 < 30
    done.set()
    acceptor.join(10)
    silent.close()
    for c in conns:
        c.close()
    # refused: nobody listens
    free = socket.socket()
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()
    with pytest.raises(pi.PIConnectionError, match="no controller answers"):
        pi.PIStage(f"pi://127.0.0.1:{port}", timeout=2)
    # lost: the controller goes away in the middle of a session
    stage = pi.PIStage(f"pi://127.0.0.1:{server.port}", timeout=1.0)
    server.stop()
    with pytest.raises(pi.PIConnectionError):
        stage.position()
    stage.close()


def test_the_wave_generator_is_stopped_whatever_happens(server, fresh, monkeypatch):
    with pi.PIStage(f"pi://127.0.0.1:{server.port}", timeout=SLOW) as stage:
        def interrupted(length):
            assert fresh.generators[0].running
            raise KeyboardInterrupt

        monkeypatch.setattr(stage, "_wait_generator", interrupted)
        with pytest.raises(KeyboardInterrupt):
            stage.run_trial(ps.paper_multi(), duration=0.1)
        assert not fresh.generators[0].running


def test_err_is_queried_after_every_command(server, fresh):
    """on the wire: every command of a trial is followed by ERR?, also on a caller's device that had
    PIPython's error check switched off (the stage switches it on, and back when it closes)"""
    dev = GCSDevice(gateway=PISocket("127.0.0.1", server.port))
    try:
        dev.errcheck = False
        with pi.PIStage(dev) as stage:
            fresh.log.clear()
            stage.run_trial(ps.paper_sine(), duration=0.01)
            log = [c for _, c in fresh.log]
            assert len(log) > 20 and log[1::2] == ["ERR?"] * (len(log) // 2) and "ERR?" not in log[0::2]
            assert {"WAV", "DRC", "WGO", "DRR?", "#9"} <= {c.split()[0] for c in log}
            with pytest.raises(pi.PIError, match="GCS error 5"):
                stage.move(10e-6)                              # servo off: refused, and heard
        assert dev.errcheck is False
    finally:
        pi.close_device(dev)


def test_a_trial_that_times_out_stops_the_wave_generator(server, fresh, monkeypatch):
    with pi.PIStage(f"pi://127.0.0.1:{server.port}", timeout=0.5) as stage:
        monkeypatch.setattr(stage, "running", lambda: True)     # the generator seems never to end
        with pytest.raises(pi.PITimeoutError, match="still runs .*; the wave generator was stopped$"):
            stage.run_trial(ps.paper_multi(), duration=0.05)
        assert not fresh.generators[0].running                  # lockstep: it would still play


def test_a_lost_connection_in_a_trial_stops_the_wave_generator_over_a_new_one(server, fresh, monkeypatch):
    """a cut connection in the middle of a trial: the stage (opened from a URL) reconnects, stops the
    generator and says so; a caller's own device cannot be reopened: the error says to stop it"""
    def cut(stage):
        wait = stage._wait_generator

        def cut_then_wait(length):
            assert fresh.generators[0].running
            server.drop_clients()
            return wait(length)
        monkeypatch.setattr(stage, "_wait_generator", cut_then_wait)

    with pi.PIStage(f"pi://127.0.0.1:{server.port}", timeout=2.0) as stage:
        cut(stage)
        with pytest.raises(pi.PIConnectionError, match="; the wave generator was stopped over a new connection$"):
            stage.run_trial(ps.paper_multi(), duration=0.05)
        assert not fresh.generators[0].running
        monkeypatch.undo()
        assert stage.run_trial(ps.paper_multi(), duration=0.05).n == 1000    # the new connection serves
    dev = GCSDevice(gateway=PISocket("127.0.0.1", server.port))
    try:
        stage = pi.PIStage(dev, timeout=2.0)
        cut(stage)
        with pytest.raises(pi.PIConnectionError, match=r"could not be stopped: reconnect and stop it \(WGO 1 0\)"):
            stage.run_trial(ps.paper_multi(), duration=0.05)
        assert fresh.generators[0].running                      # and it was not: the message is true
        stage.close()
    finally:
        pi.close_device(dev)


def test_upload_line_segments(server, fresh):
    """PIStage.upload_line: WAV LIN segments (controller units), a new table then an appended one"""
    from piezostage.deploy.gcs.commands import line_segment

    with pi.PIStage(f"pi://127.0.0.1:{server.port}", axis="2", timeout=SLOW) as stage:
        stage.upload_line(10.0, 20.0, 300, segment=500, speed_up_down=40)
        np.testing.assert_array_equal(fresh.tables[1], line_segment(500, 10.0, 10.0, 300, 0, 40))
        stage.upload_line(20.0, 15.0, 100, append=True)
        assert fresh.tables[1].size == 600
        np.testing.assert_array_equal(fresh.tables[1][500:], line_segment(100, -5.0, 20.0, 100, 0, 0))
        with pytest.raises(pi.PIError) as exc:
            stage.upload_line(0.0, 1.0, 100, speed_up_down=60)         # 2 x 60 > 100 points
        assert exc.value.code == 17


def test_identification_record_equals_the_twin_record(server, fresh, twin):
    rec = pi.identification_record(f"pi://127.0.0.1:{server.port}", axis="1", excitation="paper-multi")
    sim = ps.simulate(twin, duration=0.5, fs=FS, axis=AXES3, seed=0,      # the excitation as received
                      excitation={"x": fresh.tables[0], "y": 0.0, "z": 0.0})
    np.testing.assert_array_equal(rec.u, sim.u[:, 0])
    np.testing.assert_array_equal(rec.y, sim.y[:, 0] * 1e6 * 1e-6)
    assert rec.dt == 1 / FS


def test_excitation_specs():
    sig, dur = pi.excitation_signal("multisine:f_min=2,f_max=500,rms=0.5,offset=3,period=0.5,scale=2")
    assert dur == 0.5 and sig.unit == "V"
    t = np.arange(10000) / FS
    v = sig(t)
    assert abs(np.mean(v) - 6.0) < 1e-9 and abs(np.std(v) - 1.0) < 1e-3
    assert pi.excitation_signal("paper-sine")[1] == 0.4
    for bad in ("paper-multi:rms=1", "chirp", "multisine:f_min", "multisine:fmax=3"):
        with pytest.raises(ParameterError):
            pi.excitation_signal(bad)
    assert pi.parse_url("pi://192.168.0.10") == ("192.168.0.10", 50000)
    assert pi.parse_url("pi://[::1]:5000") == ("::1", 5000)


def test_error_numbers_are_pipythons():
    from pipython.pidevice import gcserror

    from piezostage.deploy.gcs import CODES

    for name, (number, _) in CODES.items():
        assert getattr(gcserror, f"E{number}_{name}") == number, name


def test_run_trial_fits_a_learning_loop(server, fresh):
    """the trial interface is what trial-by-trial learning needs: records aligned sample for sample
    with the played reference. A minimal reference-modification ILC written here (zero-phase 300 Hz
    low-pass, gain 0.8, two samples of lead; not the learning library of issue 12) drives the PID
    servo's error on the multi-frequency reference down by more than 10x in three updates."""
    n = 5000
    ref = ps.multi_reference()(np.arange(n) / FS)
    f = np.fft.rfftfreq(n, 1 / FS)

    def lowpass(x):
        X = np.fft.rfft(x)
        X[f > 300.0] = 0.0
        return np.fft.irfft(X, n)

    rms = []
    with pi.PIStage(f"pi://127.0.0.1:{server.port}", cycles=2, timeout=SLOW) as stage:
        r = ref.copy()
        for _ in range(4):
            trial = stage.run_trial(r, unit="m")
            e = trial.y[-n:] - ref                       # the last cycle against the desired reference
            rms.append(float(np.sqrt(np.mean(e ** 2))))
            r = r - 0.8 * lowpass(np.roll(e, -2))
    assert rms[0] > 300e-9                               # the PID alone lags the 16/20 Hz reference
    assert rms[-1] < rms[0] / 10 and all(b < a for a, b in zip(rms, rms[1:]))


def test_learning_through_the_gcs_bridge(server, fresh, twin):
    """issue 15's must-show: ps.learning.learn() driving PIStage on the virtual controller (the twin
    under its plain PID servo) cuts the reading's tracking error on the multi-frequency reference
    >= 10x in 10 trials (model-inverse ILC from the servo's linearised loop); the learned reference,
    uploaded to the controller's wave table and played by its own generator, keeps that error."""
    from piezostage import learning as L

    ref = ps.multi_reference()
    one = L.reference_period(ref, FS)
    n = one.size
    T = L.closed_loop_response(fresh.servos[0], twin, y0=float(one.mean()))
    opts = L.ILCOptions(gain=1.0, q_cutoff=600.0, periods=2, settle=1)
    with pi.PIStage(f"pi://127.0.0.1:{server.port}", axis="1", timeout=SLOW) as stage:
        res = L.learn(stage, ref, trials=10, options=opts, response=T)
        e = res.column("e_measured_rms_permille")
        assert res.rho < 1 and np.all(np.isnan(res.column("e_rms_permille")))   # the bridge has no true x
        assert e[0] > 10.0                                   # the PID alone lags the reference (~30 per mille)
        assert e.size == 11 and e[0] / e[10] >= 10.0 and e[0] / e.min() >= 100.0   # trial 0: no learning yet
        assert e[0] / e[9] >= 10.0                        # also when trial 0 counts as one of the 10
        assert all(b < a for a, b in zip(e[:4], e[1:4]))    # monotonic while far above the noise
        ff = res.feedforward
        with pytest.raises(ParameterError, match="samples per period"):
            stage.upload_feedforward(ps.sine_reference(50.0), ff)
        points = stage.upload_feedforward(ref, ff, cycles=2)
        gen = fresh.generators[0]
        assert not gen.running and gen.cycles == 2 and stage.servo_on
        np.testing.assert_allclose(points, one + ff.values, rtol=0, atol=0)
        np.testing.assert_allclose(fresh.tables[0], points * 1e6, rtol=1e-11)    # PIPython's 12 digits
        stage.configure_recorder()
        stage.start(2)
        while stage.running():
            time.sleep(0.01)
        _, data = stage.read_record(2 * n)
        stage.stop()
    played = data[n:, 1] * 1e-6 - one                       # the second cycle against the reference
    rms = np.sqrt(np.mean(played ** 2)) / np.ptp(one) * 1e3
    assert rms < e[0] / 10 and rms < 2 * e[-1]


def test_real_time_trial_is_the_twin_record_too(pid_gains, twin):
    """with the real-time clock the commands land on whatever cycles the wall clock gives; the
    command log says which, and the record equals simulate() of that input sequence"""
    from piezostage.deploy.gcs import VirtualController

    vc = VirtualController(servo=pid_gains, lockstep=False, seed=3)
    with GCSServer(vc, port=0) as srv, pi.PIStage(f"pi://127.0.0.1:{srv.port}", timeout=SLOW) as stage:
        sig = ps.paper_sine()
        trial = stage.run_trial(sig, duration=0.1)
    k_wgo = next(k for k, c in vc.log if c == "WGO 1 1")
    assert k_wgo > 0                                        # time passed before the start
    u = np.concatenate([np.zeros(k_wgo), vc.tables[0]])   # the wave points as the controller received them
    sim = ps.simulate(twin, duration=u.size / FS, fs=FS, axis=AXES3, seed=3, excitation={"x": u, "y": 0.0, "z": 0.0})
    np.testing.assert_array_equal(trial.u, sim.u[k_wgo:, 0])
    np.testing.assert_array_equal(trial.y, sim.y[k_wgo:, 0] * 1e6 * 1e-6)
