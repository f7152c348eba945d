"""References and excitations with analytic derivatives."""

from .base import Scaled, Signal, Sum
from .broadband import FRFExcitation, Multisine, crest_factor, log_chirp, multisine
from .raster import (DEFAULT_IMAGE, Raster, ScanTriangle, Staircase, image_mask, raster_from_spec, raster_metrics,
                     raster_reference)
from .library import (Chirp, Constant, Sines, Step, Triangle, multi_reference, paper_multi, paper_sine,
                      seed_multi, seed_sine,  # noqa: F401 - deprecated names of paper_multi / paper_sine
                      sine_reference, transient_reference)

#: the paper's open-loop excitations [V] by their user-facing names (CLI ``--excitation``, suite.toml)
EXCITATIONS = {"paper-sine": paper_sine, "paper-multi": paper_multi}

__all__ = ["Signal", "Sum", "Scaled", "Constant", "Sines", "Chirp", "Step", "Triangle", "paper_sine",
           "paper_multi", "sine_reference", "multi_reference", "transient_reference", "multisine", "Multisine",
           "log_chirp", "crest_factor", "FRFExcitation", "EXCITATIONS", "Raster", "ScanTriangle", "Staircase", "raster_reference",
           "raster_from_spec", "image_mask", "raster_metrics", "DEFAULT_IMAGE"]
