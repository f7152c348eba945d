"""The GCS error numbers the virtual controller answers with, as PI numbers them.

The numbers are PI's controller error codes (the ``E<n>_PI_CNTR_...`` constants of PIPython's
``gcserror`` module; ``tests/deploy/gcs`` checks each against the installed PIPython). The short
descriptions are ours. A command that fails sets the connection's error register, which ``ERR?``
reads and clears; only the last error is kept, as on PI's controllers.
"""

from __future__ import annotations

__all__ = ["GCSFault", "CODES", "describe"]

#: name (as in PIPython's gcserror, without the ``E<n>_`` prefix) -> (number, our description)
CODES: dict[str, tuple[int, str]] = {
    "PI_CNTR_NO_ERROR": (0, "no error"),
    "PI_CNTR_PARAM_SYNTAX": (1, "parameter syntax error"),
    "PI_CNTR_UNKNOWN_COMMAND": (2, "unknown command"),
    "PI_CNTR_COMMAND_TOO_LONG": (3, "command too long (line beyond the input limit)"),
    "PI_CNTR_MOVE_WITHOUT_REF_OR_NO_SERVO": (5, "move commanded with the servo off"),
    "PI_CNTR_POS_OUT_OF_LIMITS": (7, "target position out of the travel range"),
    "PI_CNTR_STOP": (10, "controller was stopped by command"),
    "PI_CNTR_INVALID_AXIS_IDENTIFIER": (15, "invalid axis identifier"),
    "PI_CNTR_PARAM_OUT_OF_RANGE": (17, "parameter out of range"),
    "PI_CNTR_ILLEGAL_AXIS": (23, "illegal axis or channel"),
    "PI_CNTR_PARAM_NR": (24, "incorrect number of parameters"),
    "PI_CNTR_INVALID_REAL_NR": (25, "invalid floating-point number"),
    "PI_CNTR_MISSING_PARAM": (26, "parameter missing"),
    "PI_CNTR_UNKNOWN_PARAMETER": (54, "unknown parameter"),
    "PI_CNTR_INVALID_RECORDER_CHAN": (57, "data recorder table does not exist"),
    "PI_CNTR_INVALID_RECORDER_SRC_OPT": (58, "record option does not exist"),
    "PI_CNTR_INVALID_RECORDER_SRC_CHAN": (59, "record source (axis or channel) does not exist"),
    "PI_CNTR_READ_ONLY_PARAMETER": (64, "parameter is read-only"),
    "PI_CNTR_VOL_OUT_OF_LIMITS": (66, "voltage out of limits"),
    "PI_CNTR_WAVE_TOO_LARGE": (67, "wave table too large for the wave memory"),
    "PI_CNTR_WAVE_GENERATOR_ACTIVE": (73, "not allowed while the wave generator runs"),
    "PI_CNTR_NO_WAVE_SELECTED": (75, "wave generator started without a (filled) wave table"),
    "PI_CNTR_NOT_ENOUGH_RECORDED_DATA": (77, "the record table does not hold the requested data"),
    "PI_CNTR_OPENLOOP_VALUE_SET_WHEN_SERVO_ON": (79, "open-loop command with the servo on"),
    "PI_CNTR_UNKNOWN_ERROR": (555, "controller failure (see the server's log)"),
}

_BY_NUMBER = {n: d for n, d in CODES.values()}


def describe(code: int) -> str:
    """our short description of a GCS error number (``str(code)`` when it is not one we use)"""
    return _BY_NUMBER.get(int(code), f"GCS error {code}")


class GCSFault(Exception):
    """A command failed with the GCS error ``code`` (raised inside the virtual controller, turned
    into the connection's error register by the server; never leaves the server)."""

    def __init__(self, name: str, detail: str = ""):
        self.code = CODES[name][0]
        self.name = name
        self.detail = detail
        super().__init__(f"GCS error {self.code} ({CODES[name][1]})" + (f": {detail}" if detail else ""))
