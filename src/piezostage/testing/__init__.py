"""Conformance kits: the checks every piezostage controller, estimator and observer passes, shipped
for users' own implementations (in the spirit of scikit-learn's ``check_estimator``).

    from piezostage.testing import check_controller, check_estimator, check_observer

Each ``check_*`` runs a list of properties and raises ``AssertionError`` naming the first one
that fails; on success it returns a dict of measured values. The package's own test suite runs
them on every built-in family.
"""

from .controllers import check_controller, kit_stage, stress_inputs, with_input_sign_error
from .estimators import check_estimator, kit_record, rate_kit_record
from .observers import check_observer

__all__ = ["check_controller", "kit_stage", "stress_inputs", "with_input_sign_error", "check_estimator", "kit_record", "rate_kit_record", "check_observer"]
