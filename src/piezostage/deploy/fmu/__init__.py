"""FMI 2.0 co-simulation FMUs of a designed controller and of the plant (the twin or a stage model).

* :func:`export_controller_fmu` wraps the exported C of any registered controller family
  (:func:`piezostage.deploy.export_c`) in an FMI 2.0 co-simulation interface written against the
  specification (``c/fmi2_wrapper.c``): inputs y, r, r_dot, r_ddot, output u [V], the monitors as
  outputs, the design as read-only parameters with units and descriptions.
* :func:`export_plant_fmu` does the same for one axis of the plant of ``simulate``: the simulator's
  own kernels (input chain, RK4 with substeps, sensor, quantisation) translated to C, input u [V],
  outputs y (measured) and x (true), the realism items, a seed and the noise level as parameters.
* :func:`validate_fmu` (FMPy's validation) and :func:`cosimulate` (an FMPy-driven loop of a
  controller FMU and a plant FMU) check them with an independent FMI importer (``pip install
  piezostage[fmu]``).

Both are built with the system C compiler for this machine (``binaries/<platform>/``) and carry
their sources (``sources/``) so that an importer can rebuild them on another platform.
"""

from ._check import CosimResult, FMUSlave, cosimulate, run_controller_fmu, validate_fmu
from ._controller import export_controller_fmu
from ._package import FMUExport, Var, platform_folder
from ._plant import export_plant_fmu, plant_stage

__all__ = ["export_controller_fmu", "export_plant_fmu", "plant_stage", "FMUExport", "Var", "platform_folder", "validate_fmu", "FMUSlave",
           "run_controller_fmu", "cosimulate", "CosimResult"]
