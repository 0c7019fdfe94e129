"""mmdesign: fault-tolerant multicontrollers for decoupled multimodels, from YAML to verified C.

Pipeline, one module per stage: spec -> model -> design -> reference -> codegen -> build -> verify.
"""
__version__ = "0.1.0"
