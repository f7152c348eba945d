"""The whole pipeline on a stage whose hysteresis is not the paper's structure (issue 10's last must-show).

benchmarks/bench_unseen_stage.py's stage: a 500 Hz platform with no Eq. (6) hysteresis-friction,
input-side Prandtl-Ishlinskii hysteresis (four play operators on the DAC voltage) and creep, a
2.5 kHz second mode, a two-sample delay, 10 kHz. The seed's excitations are recorded on it, an hfm
model with input-side plays is identified from the paper-multi record alone (validated on
paper-sine), AISMC and PID are designed with defaults from that model, and both track the
multi-frequency reference on the stage as identified and with +30 % moving mass mounted after
identification. Nothing of the stage's own parameters enters the pipeline.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import bench_unseen_stage as bench  # noqa: E402

pytestmark = pytest.mark.slow

#: the must-show: multi RMS error [per mille] of the default AISMC, and its ratio to PID's
AISMC_LIMIT = 2.5
PID_RATIO = 4.0


@pytest.fixture(scope="module")
def pipeline():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the resonance statement (checked below through the provenance)
        return bench.pipeline(**bench.TEST_OPTIONS)


def test_identified_model(pipeline):
    """the plays are identified (the validation on a fresh record is far better than without them, RESULTS:
    29 per mille) and the static map is the stage's; the model states what its record says of the resonance"""
    model = pipeline["model"]
    assert 1 <= len(model.input_play) <= bench.TEST_OPTIONS["n_play"]
    assert pipeline["validation_permille"] < 12.0
    p, q = model.params, bench.PLATFORM
    assert p.g_u / p.k == pytest.approx(q.g_u / q.k, rel=0.06)
    res = model.provenance["resonance"]
    assert set(res) >= {"determined", "f1_bound_hz", "statement"}


@pytest.mark.parametrize("label", ["as identified", "+30 % payload"])
def test_must_show(pipeline, label):
    """issue 10's must-show: the default designs from the identified model run on the stage without saturating
    or tripping, and the AISMC tracks multi within 2.5 per mille and at least 4x better than PID, with and
    without the payload (measured 2026-12-23, benchmarks/RESULTS.md: AISMC 0.83 / 0.83 per mille, PID 10.2 /
    10.2; before the radius selection of the input plays 2.98 / 3.21 and 9.25 / 9.49)"""
    for name in ("aismc", "pid"):
        assert not isinstance(pipeline.get(name), str), pipeline[name]
    a, p = pipeline[("aismc", label)], pipeline[("pid", label)]
    assert isinstance(a, dict) and isinstance(p, dict), (a, p)
    assert a["saturated"] == 0.0 and not a["trip"] and not p["trip"], (a, p)
    assert a["rms"] <= AISMC_LIMIT, a
    assert p["rms"] >= PID_RATIO * a["rms"], (a, p)
