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
    rms, res = _rms_permille(twin, robust_design, **factors)
    assert rms <= 1.5, (factors, rms)  # issue 10 must-show
    assert not res.tripped


def test_stiffness_estimate_is_what_keeps_the_loop(robust_design, twin):
    """without the estimate (k_adapt = 0, same gains otherwise) a 30 % softer stage loses the loop"""
    with_est, res = _rms_permille(twin, robust_design, k=0.7)
    without, _ = _rms_permille(twin, robust_design.replace(k_adapt=0.0), k=0.7)
    assert without > 5 * with_est, (with_est, without)
    # and the estimate moved the right way: the model's k is too stiff by 30 %
    k_hat = res.monitors["stiffness_hat"][:, 0] / twin.nominal_params("x").k
    assert -0.5 <= float(np.mean(k_hat[-2000:])) <= -0.1


#: draws of the default uncertainty set (seed 0) that broke the first robust default (k_window 1 Hz,
#: k_adapt 10 1/s: 12.3, 9.5, 7.0, 6.8, 5.6 per mille): stiffness and force per volt off together
HARD_DRAWS = (111, 250, 225, 15, 47, 36, 86)


def test_default_design_keeps_the_hard_draws_of_the_default_set(robust_design, twin):
    from piezostage.tuning import DEFAULT_UNCERTAINTY, as_uncertainty
    from piezostage.tuning.robustness import plant_and_realism

    nominal, realism = plant_and_realism(twin)
    unc = as_uncertainty(DEFAULT_UNCERTAINTY)
    plants = [unc.draw(nominal, 0, d) for d in HARD_DRAWS]
    res = ps.simulate_batch(plants, ps.AISMC(robust_design), reference=ps.multi_reference(), duration=0.4,
                            fs=robust_design.fs, realism=realism, seed=0)
    n0 = res.x.shape[0] // 2
    r = res.r[n0:]
    rms = 1000 * np.sqrt(np.mean((res.x[n0:] - r[:, None]) ** 2, axis=0)) / np.ptp(r)
    assert np.all(rms <= 2.5), dict(zip(HARD_DRAWS, np.round(rms, 2)))
    assert not res.tripped.any()


def test_nominal_accuracy_kept(robust_design, twin):
    rms, _ = _rms_permille(twin, robust_design)
    assert rms <= 0.65
