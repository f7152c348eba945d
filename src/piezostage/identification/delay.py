"""Input-output dead time: whole samples and the fraction of a sample that remains.

A dead time of ``delay`` samples is split into whole samples (the input array shifted, its first
value held before the record, or rotated for a periodic record) and a fraction in [0, 1) that the
simulators apply in continuous time (see :mod:`.base`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["split_delay", "delay_input", "frac_delay_samples"]


def split_delay(delay: float) -> tuple[int, float]:
    """a delay in samples as (whole samples, fraction in [0, 1)); fractions below 1e-9 of a sample
    (rounding of a whole-sample dead time stored in seconds) count as zero"""
    delay = float(delay)
    d = math.floor(delay + 1e-9)
    f = delay - d
    if f < 1e-9:
        f = 0.0
    return max(d, 0), f



def delay_input(u: np.ndarray, delay: float, *, periodic: bool = False) -> tuple[np.ndarray, int, float, float]:
    """``u`` delayed by the whole samples of ``delay`` (held at u[0] before; rotated when
    ``periodic``), with (whole samples, remaining fraction, value held before the first sample)"""
    d, f = split_delay(delay)
    d = min(d, u.size)
    if periodic:
        ui = np.roll(u, d) if d > 0 else u
        return ui, d, f, float(ui[-1])
    ui = np.concatenate((np.full(d, u[0]), u[: u.size - d])) if d > 0 else u
    return ui, d, f, float(u[0])


def frac_delay_samples(ui: np.ndarray, f: float, u_before: float) -> np.ndarray:
    """sampled signal delayed by a fraction ``f`` of a sample by linear interpolation between the
    samples (used by rate-independent models, which see the input only at the samples)"""
    if f == 0.0:
        return ui
    prev = np.concatenate(([u_before], ui[:-1]))
    return (1.0 - f) * ui + f * prev
