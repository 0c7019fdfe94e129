"""mmdesign/blas.py: the OpenBLAS kernel is pinned before numpy loads, for the same bytes on every machine."""
from __future__ import annotations

import os
import subprocess
import sys

from mmdesign.blas import KERNEL, _has_avx512

PROBE = "import mmdesign, os, sys; print(os.environ.get('OPENBLAS_CORETYPE')); print('numpy' in sys.modules)"


def _kernel(**env: str) -> list[str]:
    clean = {k: v for k, v in os.environ.items() if not k.startswith(("OPENBLAS_CORETYPE", "MMDESIGN_OPENBLAS"))}
    out = subprocess.run([sys.executable, "-c", PROBE], env=clean | env, capture_output=True, text=True, check=True)
    return out.stdout.split()


def test_the_kernel_is_pinned_over_the_environments_choice_where_the_cpu_runs_it():
    kernel, loaded = _kernel(OPENBLAS_CORETYPE="Haswell")
    assert loaded == "True"  # mmdesign loads numpy, after the pin
    assert kernel == (KERNEL if _has_avx512() else "Haswell")


def test_the_user_chooses_a_kernel_or_leaves_openblas_alone():
    assert _kernel(OPENBLAS_CORETYPE="Haswell", MMDESIGN_OPENBLAS_CORETYPE="native")[0] == "Haswell"
    assert _kernel(MMDESIGN_OPENBLAS_CORETYPE="Sandybridge")[0] == "Sandybridge"
    assert _kernel(MMDESIGN_OPENBLAS_CORETYPE="native")[0] == "None"
