"""Shared fixtures of the deploy tests: one AISMC design at 10 kHz; the virtual GCS controller
(lockstep, the twin under piezostage's PID at 20 kHz) and its server on a free loopback port."""

import pytest

import piezostage as ps
from piezostage.deploy.gcs import GCSServer, VirtualController

FS = 10_000.0
GCS_FS = 20_000.0


@pytest.fixture(scope="module")
def aismc_gains(twin):
    """rule-based AISMC for the twin at FS (no tuning simulation: fast)"""
    return ps.design_aismc(twin, fs=FS, auto=False)


@pytest.fixture(scope="session")
def pid_gains(twin):
    """the virtual controller's default servo (piezostage's PID + feedforward for the twin at 20 kHz)"""
    return ps.design_pid(twin, fs=GCS_FS, kd=0.0, notch=False)   # the virtual controller's own servo


@pytest.fixture(scope="module")
def vc(pid_gains):
    """a lockstep virtual controller shared by a module's tests (each test starts with RBT)"""
    return VirtualController(servo=pid_gains, lockstep=True, seed=0)


@pytest.fixture
def fresh(vc):
    vc.reboot()
    return vc


@pytest.fixture
def server(fresh):
    with GCSServer(fresh, port=0) as srv:
        yield srv
