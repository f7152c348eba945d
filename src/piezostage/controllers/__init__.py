"""Controllers: the protocol, compiled kernels, designs."""

from .base import Controller, KernelBundle, KernelController
from .openloop import OpenLoop
from .pid import PID, PIDGains

__all__ = ["Controller", "KernelBundle", "KernelController", "OpenLoop", "PID", "PIDGains"]
