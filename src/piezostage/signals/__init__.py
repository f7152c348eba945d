"""References and excitations with analytic derivatives."""

from .base import Scaled, Signal, Sum
from .broadband import FRFExcitation, Multisine, crest_factor, log_chirp, multisine
from .raster import (DEFAULT_IMAGE, Raster, ScanTriangle, Staircase, image_mask, raster_from_spec, raster_metrics,
                     raster_reference)
from .library import (Chirp, Constant, Sines, Step, Triangle, multi_reference, seed_multi, seed_sine,
                      sine_reference, transient_reference)

EXCITATIONS = {"seed-sine": seed_sine, "seed-multi": seed_multi}

__all__ = ["Signal", "Sum", "Scaled", "Constant", "Sines", "Chirp", "Step", "Triangle", "seed_sine",
           "seed_multi", "sine_reference", "multi_reference", "transient_reference", "multisine", "Multisine",
           "log_chirp", "crest_factor", "FRFExcitation", "EXCITATIONS", "Raster", "ScanTriangle", "Staircase", "raster_reference",
           "raster_from_spec", "image_mask", "raster_metrics", "DEFAULT_IMAGE"]
