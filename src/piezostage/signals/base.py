"""Signal interface: every signal gives its value and its analytic first and second derivatives."""

from __future__ import annotations

import abc

import numpy as np

__all__ = ["Signal", "Sum", "Scaled"]


class Signal(abc.ABC):
    """A time signal s(t) with analytic derivatives.

    ``evaluate(t)`` returns ``(s, s_dot, s_ddot)`` as float arrays of the shape of ``t``. Units are
    those of the signal (V for excitations, m for references) per second and per second squared.
    """

    unit: str = ""

    @abc.abstractmethod
    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """value, first and second time derivative at times ``t`` [s]"""

    def __call__(self, t):
        return self.evaluate(t)[0]

    def derivative(self, t, order: int = 1):
        """the ``order``-th derivative (0, 1 or 2) at ``t``"""
        if order not in (0, 1, 2):
            raise ValueError(f"order must be 0, 1 or 2, got {order!r}")
        return self.evaluate(t)[order]

    def sample(self, n_steps: int, dt: float) -> np.ndarray:
        """array of shape (n_steps, 3): value and derivatives at t_k = k*dt"""
        t = np.arange(n_steps) * dt
        return np.stack(self.evaluate(t), axis=-1)

    def __add__(self, other: "Signal") -> "Signal":
        return Sum((self, other))

    def __mul__(self, gain: float) -> "Signal":
        return Scaled(self, float(gain))

    __rmul__ = __mul__


class Sum(Signal):
    """sum of signals

    ``parts``: the signals added (one unit).
    """

    def __init__(self, parts):
        self.parts = tuple(parts)
        self.unit = self.parts[0].unit if self.parts else ""

    def evaluate(self, t):
        t = np.asarray(t, dtype=float)
        out = [np.zeros_like(t) for _ in range(3)]
        for p in self.parts:
            for o, v in zip(out, p.evaluate(t)):
                o += v
        return tuple(out)

    def __repr__(self):
        return " + ".join(map(repr, self.parts))


class Scaled(Signal):
    """gain * signal"""

    def __init__(self, signal: Signal, gain: float):
        self.signal, self.gain = signal, gain
        self.unit = signal.unit

    def evaluate(self, t):
        return tuple(self.gain * v for v in self.signal.evaluate(t))

    def __repr__(self):
        return f"{self.gain!r} * {self.signal!r}"
