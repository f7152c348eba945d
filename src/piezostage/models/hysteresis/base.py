"""The interface every hysteresis family satisfies.

A hysteresis model is a *rate-independent* operator from an input path w(t) to an output: its
output at a sample depends only on the sequence of input values visited (the path), never on how
fast it was travelled. Between two samples the input is taken to move monotonically (a straight
increment), so a model driven by samples is exact whenever the true path is monotone between
consecutive samples (reversals fall on samples).

The state lives outside the object (diffrax style): ``init_state()`` gives the initial state,
``step(state, w)`` returns ``(output, new_state)`` without touching its argument, and
``simulate(w)`` runs the same update in a compiled loop.

Families (one file each): :class:`~.hfm.HysteresisFriction` (the paper's z-model, input x [m],
output beta0*z [N]), :class:`~.bouc_wen.BoucWen` (input y [m], output z [N]) and
:class:`~.prandtl_ishlinskii.PrandtlIshlinskii` (any consistent units, e.g. V -> V).
"""

from __future__ import annotations

import abc
from typing import ClassVar

import numpy as np

from ..._validation import finite_array
from ...errors import ParameterError, SimulationError

__all__ = ["HysteresisModel"]


class HysteresisModel(abc.ABC):
    """Abstract rate-independent hysteresis operator driven by the input path ``w``.

    Subclasses are frozen dataclasses holding their parameters and initial state, and define
    ``input_unit`` / ``output_unit`` (SI strings, "-" when the family is unit-agnostic).
    """

    __slots__ = ()

    input_unit: ClassVar[str] = "-"
    output_unit: ClassVar[str] = "-"

    @abc.abstractmethod
    def init_state(self) -> np.ndarray:
        """the initial state as a new float64 1-D array (layout documented by each family)"""

    @abc.abstractmethod
    def step(self, state, w) -> tuple[float, np.ndarray]:
        """advance from ``state`` along a straight increment to the input value ``w``.

        Returns ``(output, new_state)``; ``state`` is not modified. Units: ``w`` in
        :attr:`input_unit`, ``output`` in :attr:`output_unit`.
        """

    @abc.abstractmethod
    def simulate(self, w, *, state=None) -> np.ndarray:
        """outputs (same shape as the 1-D input path ``w``) from ``state`` (default
        :meth:`init_state`), computed in a compiled loop; equal to repeated :meth:`step` calls"""

    def inverse(self) -> "HysteresisModel":
        """the inverse operator (output -> input) when the family has one in closed form"""
        raise NotImplementedError(f"{type(self).__name__} has no closed-form inverse operator")

    # -- helpers for subclasses ----------------------------------------------------------------
    def _state(self, state, size: int) -> np.ndarray:
        """``state`` (or the initial state when None) validated as a fresh float64 array of ``size``"""
        if state is None:
            return self.init_state()
        arr = np.array(finite_array("state", state, ndim=1), dtype=np.float64, copy=True)
        if arr.shape != (size,):
            raise ParameterError(f"state of {type(self).__name__} must have shape ({size},), got {arr.shape}")
        return arr

    @staticmethod
    def _path(w) -> np.ndarray:
        """the input path as a contiguous finite float64 1-D array"""
        return np.ascontiguousarray(finite_array("w", w, ndim=1))

    @staticmethod
    def _sample(w) -> float:
        """one finite input sample as a float"""
        arr = finite_array("w", w, ndim=0)
        return float(arr)

    def _raise_status(self, status: int) -> None:
        if status != 0:
            raise SimulationError(f"{type(self).__name__}.simulate: the state became non-finite "
                                  "(input path too long or parameters that make z grow without bound)")
