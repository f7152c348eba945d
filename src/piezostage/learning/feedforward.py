"""A learned feedforward: one period of a correction, played periodically from t = 0."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._validation import finite_array, real
from ..errors import DataError, ParameterError
from .periodic import spectral_derivatives

__all__ = ["Feedforward", "load_feedforward", "ADDS_TO"]

#: what a feedforward is added to: the reference the controller sees [m], or the controller's output [V]
ADDS_TO = ("reference", "u")


@dataclass(frozen=True, slots=True, kw_only=True)
class Feedforward:
    """One period ``values`` added to the ``adds_to`` signal: ``"reference"`` [m], the reference the
    controller (or a closed servo) is given, or ``"u"`` [V], the controller's output (the voltage
    to the amplifier, before the supervisor); sampled at ``fs`` [Hz], aligned with the reference
    from t = 0 (sample k of a run adds ``values[k mod N]``). ``reference``: the name of the reference it was
    learned for; ``info``: how it was learned (JSON-able)."""

    values: np.ndarray
    fs: float
    adds_to: str = "reference"
    reference: str = ""
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        v = finite_array("values", self.values, ndim=1).copy()
        if v.shape[0] < 2:
            raise ParameterError(f"a feedforward period needs at least 2 samples, got {v.shape[0]}")
        v.setflags(write=False)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "fs", real("fs", self.fs, positive=True))
        if self.adds_to not in ADDS_TO:
            raise ParameterError(f"adds_to must be one of {ADDS_TO}, got {self.adds_to!r}")

    @property
    def n(self) -> int:
        """samples per period"""
        return int(self.values.shape[0])

    @property
    def period(self) -> float:
        """[s]"""
        return self.n / self.fs

    def applied(self, reference, period: float | None = None) -> np.ndarray:
        """one period of ``reference`` (a periodic Signal, or one period of samples at ``fs`` [m])
        with the correction added: what a wave generator plays from then on (the learned reference;
        a feedforward on the controller's output has none)"""
        if self.adds_to != "reference":
            raise ParameterError(f"this feedforward adds to {self.adds_to!r}, not to the reference: it has no learned reference")
        if isinstance(reference, np.ndarray) or isinstance(reference, (list, tuple)):
            r = finite_array("reference", reference, ndim=1)
        else:
            from .periodic import reference_period

            r = reference_period(reference, self.fs, period)
        if r.shape[0] != self.n:
            raise ParameterError(f"the feedforward has {self.n} samples per period at {self.fs:g} Hz, "
                                 f"the reference's period has {r.shape[0]}")
        return r + self.values

    def samples(self, n_steps: int, dt: float) -> np.ndarray:
        """(n_steps, 3) value and exact derivatives (of the period's trigonometric interpolant) at t_k = k dt"""
        if abs(dt * self.fs - 1.0) > 1e-9:
            raise ParameterError(f"the feedforward was learned at {self.fs:g} Hz, the run samples at {1 / dt:g} Hz")
        one = spectral_derivatives(self.values, self.fs)
        reps = -(-int(n_steps) // self.n)
        return np.tile(one, (reps, 1))[: int(n_steps)]

    def save(self, path) -> Path:
        """write ``feedforward.npz`` atomically (values [m], fs [Hz], adds_to, reference, info as JSON)

        ``path``: the file written.
        """
        import json

        from .. import io as pio

        return pio.write_npz(path, {"values": self.values, "fs": np.array(self.fs), "adds_to": np.array(self.adds_to),
                                    "reference": np.array(self.reference),
                                    "info": np.array(json.dumps(self.info, allow_nan=False))})


def load_feedforward(path) -> Feedforward:
    """read what :meth:`Feedforward.save` wrote; a clear :class:`DataError` otherwise

    ``path``: the ``.npz`` file.
    """
    import json

    p = Path(path)
    if not p.is_file():
        raise DataError(f"feedforward file {str(p)!r} does not exist")
    try:
        with np.load(p, allow_pickle=False) as z:
            missing = [k for k in ("values", "fs", "adds_to") if k not in z.files]
            if missing:
                raise DataError(f"{str(p)!r} is not a piezostage feedforward: no {missing[0]!r} array")
            info = json.loads(str(z["info"])) if "info" in z.files else {}
            return Feedforward(values=z["values"], fs=float(z["fs"]), adds_to=str(z["adds_to"]),
                               reference=str(z["reference"]) if "reference" in z.files else "", info=info)
    except DataError:
        raise
    except (OSError, ValueError) as exc:
        if isinstance(exc, ParameterError):
            raise DataError(f"{str(p)!r}: {exc}") from None
        raise DataError(f"cannot read feedforward {str(p)!r}: {exc}") from None
