"""FMI 2.0 co-simulation FMUs of a designed controller.

* :func:`export_controller_fmu` wraps the exported C of any registered controller family
  (:func:`piezostage.deploy.export_c`) in an FMI 2.0 co-simulation interface written against the
  specification (``c/fmi2_wrapper.c``): inputs y, r, r_dot, r_ddot, output u [V], the monitors as
  outputs, the design as read-only parameters with units and descriptions.
* :func:`validate_fmu` (FMPy's validation) and :func:`cosimulate` (an FMPy-driven loop of a
  controller FMU and a plant FMU with the same variables y, u) check them with an independent FMI importer (``pip install
  piezostage[fmu]``).

They are built with the system C compiler for this machine (``binaries/<platform>/``) and carry
their sources (``sources/``) so that an importer can rebuild them on another platform.
"""

from ._check import CosimResult, FMUSlave, cosimulate, run_controller_fmu, validate_fmu
from ._controller import export_controller_fmu
from ._package import FMUExport, Var, platform_folder

__all__ = ["export_controller_fmu", "FMUExport", "Var", "platform_folder", "validate_fmu", "FMUSlave",
           "run_controller_fmu", "cosimulate", "CosimResult"]
