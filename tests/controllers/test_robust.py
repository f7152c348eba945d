"""Robustness of the default AISMC design (issue 10): the true stage's stiffness 30 % off or its mass
doubled. Short runs (0.4 s, multi-frequency reference, RMS over the last half, twin realism without
its fixed mismatch) that fail if the online stiffness estimate or the robust bandwidth margin regress."""

import numpy as np
import pytest

import piezostage as ps


@pytest.fixture(scope="module")
def robust_design(twin):
    return ps.design_aismc(twin)


def _rms_permille(twin, gains, **factors):
    nom = twin.nominal_params("x")
    p = nom.replace(**{k: getattr(nom, k) * v for k, v in factors.items()})
    stage = ps.Stage(x=p, y=p, z=p, realism=twin.realism.replace(mismatch=None))
    res = ps.simulate(stage, controller=ps.AISMC(gains), reference=ps.multi_reference(), duration=0.4, fs=gains.fs,
                      seed=0)
    n0 = res.x.shape[0] // 2
    e = res.x[n0:, 0] - res.r[n0:, 0]
    return 1000 * float(np.sqrt(np.mean(e**2))) / float(np.ptp(res.r[n0:, 0])), res


def test_default_design_is_the_robust_variant(robust_design, twin):
    assert robust_design.k_adapt > 0
    plain = ps.design_aismc(twin, variant="as-written", auto=False)
    assert plain.k_adapt == 0
    with pytest.raises(ps.ParameterError, match="variant"):
        ps.design_aismc(twin, variant="robustest", auto=False)


@pytest.mark.parametrize("factors", [{"k": 0.7}, {"k": 1.3}, {"m": 2.0}])
def test_default_design_survives_stiffness_and_mass_errors(robust_design, twin, factors):
    rms, _ = _rms_permille(twin, robust_design, **factors)
    assert rms <= 2.0, (factors, rms)


def test_stiffness_estimate_is_what_keeps_the_loop(robust_design, twin):
    """without the estimate (k_adapt = 0, same gains otherwise) a 30 % softer stage loses the loop"""
    with_est, res = _rms_permille(twin, robust_design, k=0.7)
    without, _ = _rms_permille(twin, robust_design.replace(k_adapt=0.0), k=0.7)
    assert without > 5 * with_est, (with_est, without)
    # and the estimate moved the right way: the model's k is too stiff by 30 %
    k_hat = res.monitors["stiffness_hat"][:, 0] / twin.nominal_params("x").k
    assert -0.5 <= float(np.mean(k_hat[-2000:])) <= -0.1


def test_nominal_accuracy_kept(robust_design, twin):
    rms, _ = _rms_permille(twin, robust_design)
    assert rms <= 0.65
