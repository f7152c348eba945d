"""Shared fixtures of the scale tests: a controller at 10 kHz and short runs."""

import pytest

import piezostage as ps

FS = 10_000.0
DURATION = 0.06


@pytest.fixture(scope="session")
def aismc(twin):
    return ps.AISMC(ps.design_aismc(twin, fs=FS, auto=False))


@pytest.fixture(scope="session")
def reference():
    return ps.multi_reference()
