"""The packed plant rows (``models._kernels.pack_plants``) against the layout written out by hand, and the
RK4 rate check (``fastest_rates``, ``simulation.engine.check_rate``) against a per-row reference, and the
converters' quantiser (``quantize``)."""

import math

import numpy as np
import pytest

import piezostage as ps
from piezostage.errors import ParameterError
from piezostage.models import _kernels as K
from piezostage.models.params import IDX
from piezostage.scale import Uncertainty
from piezostage.simulation.engine import _RK4_MARGIN, check_rate


def _plants(n=7):
    nom = ps.digital_twin().nominal_params("x")
    return [Uncertainty.parse("m=0.1,k=0.1,beta0=0.2,sigma1=0.2,psi3=0.2").draw(nom, 3, b) for b in range(n)]


def _expected_row(p, r):
    """the row of plant p under realism r, entry by entry from the layout's definitions"""
    row = np.zeros(K.N_PLANT_P)
    for name in ("m", "c", "k", "g_u", "sigma0", "sigma1", "beta0", "beta1", "u_min", "u_max"):
        row[IDX[name]] = getattr(p, name)
    row[IDX["psi1"]], row[IDX["psi3"]], row[IDX["psi5"]] = p.psi
    row[IDX["m"]] = p.m + r.payload_mass
    row[K.P_AMP_W], row[K.P_SENS_W] = 2 * math.pi * r.amp_bandwidth, 2 * math.pi * r.sensor_bandwidth
    if r.mode2_kappa > 0:
        row[K.P_W2], row[K.P_ZETA2], row[K.P_KAPPA2] = 2 * math.pi * r.mode2_freq, r.mode2_zeta, r.mode2_kappa
    if r.creep_amplitude > 0:
        row[K.P_CA1] = row[K.P_CA2] = r.creep_amplitude / 2
        row[K.P_CR1], row[K.P_CR2] = 1 / r.creep_tau[0], 1 / r.creep_tau[1]
    row[K.P_DAC_LSB] = r.dac_range / 2 ** r.dac_bits if r.dac_bits > 0 else 0.0
    row[K.P_ADC_LSB] = r.adc_range / 2 ** r.adc_bits if r.adc_bits > 0 else 0.0
    row[K.P_SLEW], row[K.P_DELAY], row[K.P_NOISE] = r.slew_rate, r.delay_samples, r.noise_rms
    row[K.P_KC] = r.contact_stiffness * p.k
    row[K.P_CC] = r.contact_damping if r.contact_stiffness > 0 else 0.0
    row[K.P_XC] = r.contact_position
    row[K.P_NPLAY] = len(r.input_play)
    row[K.P_PLAY_W0] = 1 - sum(w for _, w in r.input_play)
    for i, (radius, weight) in enumerate(r.input_play):
        row[K.P_PLAY_R + i], row[K.P_PLAY_W + i] = radius, weight
    return row


_TWIN = ps.digital_twin().realism
_REALISMS = {
    "twin": _TWIN,
    "ideal": ps.Realism.ideal(),
    "payload, contact, plays": _TWIN.replace(payload_mass=0.02, contact_stiffness=0.5, contact_damping=3.0,
                                             contact_position=2e-6, input_play=((0.5, 0.2), (1.5, 0.1))),
}


@pytest.mark.parametrize("name", list(_REALISMS))
def test_pack_plants_is_the_layout(name):
    r = _REALISMS[name]
    plants = _plants()
    rows = K.pack_plants(plants, r)
    assert rows.shape == (len(plants), K.N_PLANT_P)
    for p, row in zip(plants, rows):
        np.testing.assert_array_equal(row, _expected_row(p, r))
        np.testing.assert_array_equal(K.pack_plant(p, r), row)


def _rate(row):
    """the rate check's reference, one row at a time"""
    m = row[IDX["m"]]
    rates = [math.sqrt((row[IDX["k"]] + row[K.P_KC] + 2 * row[IDX["beta0"]] * row[IDX["sigma0"]]) / m),
             (row[IDX["c"]] + row[K.P_CC]) / m]
    rates += [row[K.P_AMP_W]] if row[K.P_AMP_W] > 0 else []
    rates += [row[K.P_SENS_W]] if row[K.P_SENS_W] > 0 else []
    rates += [row[K.P_W2]] if row[K.P_KAPPA2] > 0 else []
    return max(rates)


@pytest.mark.parametrize("name", list(_REALISMS))
def test_fastest_rates_per_row(name):
    rows = K.pack_plants(_plants(), _REALISMS[name])
    got = K.fastest_rates(rows)
    np.testing.assert_allclose(got, [_rate(row) for row in rows], rtol=1e-15)
    assert K.fastest_rate(rows[2]) == pytest.approx(_rate(rows[2]), rel=1e-15)


def test_check_rate_says_what_is_wrong():
    rows = K.pack_plants(_plants(), _TWIN)
    rate = max(_rate(row) for row in rows)
    fs = 20e3
    need = math.ceil(rate / fs / _RK4_MARGIN)   # the check's margin: h * rate <= _RK4_MARGIN
    check_rate(fs, need, rows)          # enough substeps: no error
    with pytest.raises(ParameterError, match=f"substeps >= {need}"):
        check_rate(fs, need - 1, rows)
    bad = rows.copy()
    bad[3, IDX["m"]] = 0.0              # no mass: no finite rate
    with pytest.raises(ParameterError, match="not finite"):
        check_rate(fs, 10, bad)


def test_quantize_rounds_to_the_step_and_keeps_non_finite_values():
    rng = np.random.default_rng(5)
    lsb = 2.0 ** -14 * 20.0                       # a 14-bit converter over 20 units
    v = rng.uniform(-12.0, 12.0, 2000)
    got = np.array([K.quantize(x, lsb) for x in v])
    # the reference: Python's round half up on the grid
    np.testing.assert_array_equal(got, [math.floor(x / lsb + 0.5) * lsb for x in v])
    assert K.quantize(0.5 * lsb, lsb) == lsb and K.quantize(-0.5 * lsb, lsb) == 0.0
    assert K.quantize(0.3, 0.0) == 0.3           # no converter: the value itself
    # a non-finite or huge value is not turned into a finite one (an int64 round trip would)
    assert math.isnan(K.quantize(math.nan, lsb))
    assert K.quantize(math.inf, lsb) == math.inf and K.quantize(-math.inf, lsb) == -math.inf
    assert K.quantize(1e30, 1e-9) == pytest.approx(1e30, rel=1e-15)
