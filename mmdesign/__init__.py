"""mmdesign: fault-tolerant multicontrollers for decoupled multimodels, from YAML to verified C.

Pipeline, one module per stage: spec -> model -> design -> reference -> codegen -> build -> verify.
The public Python API (docs/api.md) is what this module exports; it is a thin shell over the
stages (:mod:`mmdesign.api`, :mod:`mmdesign.control_io`).

>>> import mmdesign
>>> spec = mmdesign.load_spec("specs/numerical.yaml")
>>> spec.Nm, spec.orders
(2, (2, 3))
"""
from . import blas  # noqa: F401  (first: pins the OpenBLAS kernel before numpy loads; mmdesign/blas.py)
from .api import (Controller, Design, GeneratedController, MimoTrajectory, PartialModel, Spec, Summary, Trajectory,
                  VerifyReport, design, from_control, generate, load_design, load_spec, simulate, verify)
from .errors import DesignError, MmdesignError, SpecError, UsageError, VerifyError
from .version import __version__

__all__ = ["load_spec", "design", "load_design", "simulate", "generate", "verify", "from_control",
           "Spec", "PartialModel", "Design", "Controller", "Summary", "Trajectory", "MimoTrajectory",
           "GeneratedController", "VerifyReport", "SpecError", "DesignError", "VerifyError", "UsageError", "MmdesignError", "__version__"]
