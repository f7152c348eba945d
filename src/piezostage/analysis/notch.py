"""Notch and inverse-notch filters at identified resonances (issue 13, item 4).

One second-order section covers both::

    N(s) = (s^2 + 2 zeta_z w s + w^2) / (s^2 + 2 zeta_p w s + w^2)

* a **notch** (zeta_z < zeta_p) at a lightly damped mode of the plant: with zeta_z = 0 the ideal
  notch (zeros on the imaginary axis, infinite depth), with zeta_z = the mode's damping the
  model-inverting notch (its zeros cancel the mode's poles; depth zeta_z / zeta_p);
* an **inverse notch** (zeta_z > zeta_p) at an anti-resonance (lightly damped zeros of the plant):
  its poles cancel them.

|N| = 1 far from w, |N(jw)| = zeta_z / zeta_p. The filter is discretised by the bilinear (Tustin)
transform pre-warped at w, so that the discrete filter has its notch exactly at f:
s = K (z - 1)/(z + 1), K = w / tan(w T / 2). The same biquad coefficients (b0, b1, b2, a1, a2) run
in the controllers' kernels (AISMC: ``notch_freq``, ``notch_q`` on y, zeta_z = 0,
zeta_p = 1 / (2 notch_q); PID: ``notch_freq``, ``notch_q``, ``notch_zeta``).

:func:`notches_for` designs them automatically from the resonances of a measured FRF
(:func:`~piezostage.analysis.find_resonances`) or the modes of a model
(:meth:`~piezostage.analysis.LinearPlant.modes`); :func:`apply_notch` puts one into a controller's
gains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validation import choice, real
from ..errors import ParameterError

__all__ = ["Notch", "design_notch", "design_inverse_notch", "notches_for", "apply_notch"]


@dataclass(frozen=True, slots=True, kw_only=True)
class Notch:
    """A second-order notch / inverse notch (see the module docstring), sampled at ``fs``."""

    f_hz: float
    """centre frequency [Hz]"""
    zeta_zero: float
    """damping ratio of the zeros [-] (0 = ideal notch)"""
    zeta_pole: float
    """damping ratio of the poles [-] (> 0)"""
    fs: float
    """sampling rate [Hz]"""

    def __post_init__(self):
        fs = real("fs", self.fs, positive=True)
        object.__setattr__(self, "fs", fs)
        object.__setattr__(self, "f_hz", real("f_hz", self.f_hz, positive=True, high=0.5 * fs * (1 - 1e-9)))
        object.__setattr__(self, "zeta_zero", real("zeta_zero", self.zeta_zero, nonnegative=True))
        object.__setattr__(self, "zeta_pole", real("zeta_pole", self.zeta_pole, positive=True))

    @property
    def kind(self) -> str:
        """"notch" (zeta_z < zeta_p) or "inverse-notch\""""
        return "notch" if self.zeta_zero < self.zeta_pole else "inverse-notch"

    @property
    def depth_db(self) -> float:
        """|N| at the centre [dB] (-inf for the ideal notch)"""
        return 20 * math.log10(self.zeta_zero / self.zeta_pole) if self.zeta_zero > 0 else -math.inf

    @property
    def q(self) -> float:
        """quality factor of the poles 1 / (2 zeta_p) (the AISMC's ``notch_q``)"""
        return 1.0 / (2.0 * self.zeta_pole)

    def coefficients(self) -> tuple[float, float, float, float, float]:
        """(b0, b1, b2, a1, a2) of the pre-warped Tustin biquad, a0 = 1 (the kernels' layout)"""
        from ..controllers._common import notch_coefficients

        return notch_coefficients(self.f_hz, self.zeta_zero, self.zeta_pole, self.fs)

    def frequency_response(self, f_hz) -> np.ndarray:
        """N(e^{j 2 pi f / fs}) of the discrete filter

        ``f_hz``: frequencies [Hz].
        """
        b0, b1, b2, a1, a2 = self.coefficients()
        zi = np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float) / self.fs)
        return (b0 + b1 * zi + b2 * zi * zi) / (1 + a1 * zi + a2 * zi * zi)

    def discrete(self):
        """the filter as a discrete python-control transfer function"""
        import control as ct

        b0, b1, b2, a1, a2 = self.coefficients()
        return ct.tf([b0, b1, b2], [1.0, a1, a2], 1.0 / self.fs)

    def continuous(self):
        """N(s) as a python-control transfer function"""
        import control as ct

        w = 2 * math.pi * self.f_hz
        return ct.tf([1.0, 2 * self.zeta_zero * w, w * w], [1.0, 2 * self.zeta_pole * w, w * w])


def design_notch(f_hz: float, *, fs: float, zeta: float = 0.0, zeta_pole: float | None = None,
                 depth_db: float | None = None, width: float = 0.3) -> Notch:
    """A notch at ``f_hz`` [Hz] for a digital loop at ``fs`` [Hz].

    ``zeta``: damping of the zeros [-]; 0 (default) is the ideal notch, the mode's damping ratio
    the model-inverting notch. The poles: ``zeta_pole`` [-] directly, or from ``depth_db`` (< 0:
    zeta_pole = zeta / 10^(depth/20), for zeta > 0), or ``width`` (the default, zeta_pole = width/2:
    the -3 dB band of the ideal notch is about ``width`` times f wide).
    """
    fs = real("fs", fs, positive=True)
    zeta = real("zeta", zeta, nonnegative=True)
    if zeta_pole is None:
        if depth_db is not None:
            depth_db = real("depth_db", depth_db, high=-1e-6)
            if zeta == 0:
                raise ParameterError("depth_db needs zeta > 0 (the ideal notch, zeta = 0, is infinitely deep)")
            zeta_pole = zeta / 10 ** (depth_db / 20)
        else:
            zeta_pole = 0.5 * real("width", width, positive=True)
    zp = real("zeta_pole", zeta_pole, positive=True)
    if zp <= zeta:
        raise ParameterError(f"a notch needs zeta_pole > zeta (the zeros' damping), got zeta_pole={zp:g}, zeta={zeta:g}")
    return Notch(f_hz=f_hz, zeta_zero=zeta, zeta_pole=zp, fs=fs)


def design_inverse_notch(f_hz: float, *, fs: float, zeta: float, zeta_zero: float = 0.5) -> Notch:
    """An inverse notch cancelling an anti-resonance at ``f_hz`` [Hz] of damping ``zeta`` [-] (its
    poles), with zeros of damping ``zeta_zero`` [-] (> zeta)

    ``fs``: the loop's sampling rate [Hz].
    """
    zeta = real("zeta", zeta, positive=True)
    zz = real("zeta_zero", zeta_zero, positive=True)
    if zz <= zeta:
        raise ParameterError(f"an inverse notch needs zeta_zero > zeta, got zeta_zero={zz:g}, zeta={zeta:g}")
    return Notch(f_hz=f_hz, zeta_zero=zz, zeta_pole=zeta, fs=real("fs", fs, positive=True))


def _mode(m) -> tuple[float, float]:
    if isinstance(m, dict):
        return float(m["f_hz"]), float(m["zeta"])
    return float(m.f_hz), float(m.zeta)


def notches_for(modes, *, fs: float, f_min: float = 0.0, max_zeta: float = 0.1, style: str = "ideal",
                width: float = 0.3, depth_db: float = -20.0) -> list[Notch]:
    """Notches at the lightly damped modes (zeta <= ``max_zeta``) at or above ``f_min`` [Hz] and
    below Nyquist: ``modes`` from :func:`~piezostage.analysis.find_resonances` (Resonance) or
    :meth:`~piezostage.analysis.LinearPlant.modes` (dicts with ``f_hz``, ``zeta``).

    ``style`` "ideal": zeros on the unit circle, pole damping ``width``/2; "inverting": zeros at
    the mode's damping, poles ``depth_db`` deeper.

    ``fs``: the loop's sampling rate [Hz].
    """
    fs = real("fs", fs, positive=True)
    choice("style", style, ("ideal", "inverting"))
    out = []
    for m in modes:
        f, z = _mode(m)
        if f < f_min or f >= 0.5 * fs or not (0 < z <= max_zeta):
            continue
        if style == "ideal":
            out.append(design_notch(f, fs=fs, width=width))
        else:
            out.append(design_notch(f, fs=fs, zeta=z, depth_db=depth_db))
    return out


def apply_notch(gains, notch: Notch):
    """``gains`` with ``notch`` on the measurement: AISMC (``notch_freq``/``notch_q``, ideal notches
    only: its notch has its zeros on the unit circle) and PID gains (``notch_freq``, ``notch_q``,
    ``notch_zeta``: any notch or inverse notch)"""
    from ..controllers.aismc import AISMCGains

    if not isinstance(notch, Notch):
        raise ParameterError(f"notch must be a Notch, got {type(notch).__name__}")
    if abs(notch.fs - gains.fs) > 1e-9 * gains.fs:
        raise ParameterError(f"the notch is designed for fs = {notch.fs:g} Hz, the controller runs at {gains.fs:g} Hz")
    if isinstance(gains, AISMCGains):
        if notch.zeta_zero != 0.0:
            raise ParameterError("the AISMC's notch on y is the ideal notch (zeta_zero = 0); design it with "
                                 "design_notch(f, fs=..., zeta=0) or notches_for(..., style='ideal')")
        return gains.replace(notch_freq=notch.f_hz, notch_q=notch.q)
    fields = getattr(type(gains), "__dataclass_fields__", {})
    if "notch_freq" in fields and "notch_zeta" in fields:
        import dataclasses

        return dataclasses.replace(gains, notch_freq=notch.f_hz, notch_zeta=notch.zeta_zero, notch_q=notch.q)
    raise ParameterError(f"{type(gains).__name__} has no notch; notches run in the AISMC and the PID")
