"""The whole pipeline on a stage that is not the digital twin (issue #4).

A stage with other parameters (10 kHz sampling, 3 nm sensor noise, a second mode near 3 kHz, other
mass, stiffness, damping and hysteresis, its own mismatch-free "true" plant) is recorded with the
seed's excitations; the CLI identifies an hfm model from the recording alone, designs AISMC and PID
with defaults only, and the designed controllers track the multi-frequency reference on the stage.
"""


import numpy as np
import pytest

import piezostage as ps
from piezostage.io import write_csv
from piezostage.cli import main
from piezostage.models import Realism, Stage, StageParams

FS = 10e3

OTHER = StageParams(m=0.32, b=70.0, k=3.2e6, T=2.6, k_am=20.0, psi=(0.0, 2.5e13, 0.0), sigma0=1.0, sigma1=3.2e4,
                    beta0=1.4e6, beta1=3.0, beta2=15.0)
REALISM = Realism(noise_rms=3e-9, adc_bits=16, adc_range=150e-6, dac_bits=16, delay_samples=1, amp_bandwidth=2.5e3,
                  sensor_bandwidth=8e3, mode2_freq=3.0e3, mode2_zeta=0.015, mode2_kappa=0.012, coupling_xy=0.0,
                  mismatch=None)
STAGE = Stage(x=OTHER, realism=REALISM, name="other-stage")


def _record(tmp_path, excitation, name, seed):
    res = ps.simulate(STAGE, excitation=excitation, duration=1.0, fs=FS, seed=seed)
    path = tmp_path / name
    write_csv(path, {"t_s": res.t, "u_V": res.u[:, 0], "y_um": res.y[:, 0] * 1e6})
    return path


def _track(ctrl):
    ref = ps.multi_reference()
    res = ps.simulate(STAGE, controller=ctrl, reference=ref, duration=0.75, fs=FS, seed=7)
    w = res.window(0.25)
    e = res.error[w, 0]
    rng = np.ptp(res.r[w, 0])
    return np.sqrt(np.mean(e**2)) / rng * 1e3, res


@pytest.mark.slow
def test_identify_design_track_on_another_stage(tmp_path):
    rec = _record(tmp_path, ps.paper_multi(), "multi.csv", seed=1)
    val = _record(tmp_path, ps.paper_sine(), "sine.csv", seed=2)
    model_path = tmp_path / "model.json"
    assert main(["identify", str(rec), "--family", "hfm", "--input", "u_V", "--output", "y_um", "--output-unit", "um",
                 "--validate", str(val), "--quiet", "--out", str(model_path)]) == 0
    model = ps.load_model(model_path)
    assert model.dynamics == "full"
    # the identified invariants are close to the stage's (the record alone, no knowledge of OTHER)
    inv, true = model.params.invariants(), OTHER.invariants()
    for key in ("k/m", "g_u/m", "beta0*sigma0/m", "sigma1"):
        assert inv[key] == pytest.approx(true[key], rel=0.1), key

    for kind in ("aismc", "pid"):
        assert main(["design", str(model_path), "--family", kind, "--fs", str(int(FS)),
                     "--out", str(tmp_path / f"{kind}.json")]) == 0
    aismc = ps.load_controller(tmp_path / "aismc.json")
    pid = ps.load_controller(tmp_path / "pid.json")
    e_aismc, res = _track(aismc)
    e_pid, _ = _track(pid)
    assert e_aismc <= 4.6, e_aismc
    assert e_aismc < e_pid
    assert np.all(res.u[res.window(0.25), 0] < STAGE.x.u_max)  # no saturation
    print(f"other stage: AISMC multi {e_aismc:.2f} per mille, PID {e_pid:.2f} per mille")
