"""Shared fixtures of the deploy tests: the digital twin and one AISMC design at 10 kHz."""

import pytest

import piezostage as ps

FS = 10_000.0


@pytest.fixture(scope="module")
def aismc_gains(twin):
    """rule-based AISMC for the twin at FS (no tuning simulation: fast)"""
    return ps.design_aismc(twin, fs=FS, auto=False)
