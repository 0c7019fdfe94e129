"""One OpenBLAS kernel on every x86-64 machine that can run it, for reproducible output.

OpenBLAS (under numpy and scipy) picks its kernels for the CPU it finds (DYNAMIC_ARCH). Different
kernels round differently in the last bits, and the design's numbers are printed to 17 digits into the
generated C and the identified specs: the same spec gave other bytes on an AMD EPYC (Zen kernels) than
on the Intel machine that wrote the committed files (SkylakeX kernels), and the golden tests failed
there. Pinning the SkylakeX kernels wherever the CPU has AVX-512 (Intel Skylake-SP and later, AMD Zen 4
and later) gives the same bytes on both, whatever OPENBLAS_CORETYPE the machine's environment sets (some
set Haswell, whose kernels round differently again). A machine without AVX-512 keeps OpenBLAS's own
choice, and its last bits may differ (docs/method.md, "Reproducible output").
``MMDESIGN_OPENBLAS_CORETYPE`` chooses: a kernel name pins that kernel, ``native`` leaves the environment
and OpenBLAS alone.

It must run before numpy is first imported: :mod:`mmdesign` imports it first.
"""
from __future__ import annotations

import os
import platform

KERNEL = "SkylakeX"


def _has_avx512() -> bool:
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return "avx512f" in line.split()
    except OSError:
        return False
    return False


def pin_kernel() -> None:
    """Set OPENBLAS_CORETYPE for this process and its children (Dask workers, the CLI's subprocesses)."""
    choice = os.environ.get("MMDESIGN_OPENBLAS_CORETYPE", "")
    if choice == "native":
        return
    if choice:
        os.environ["OPENBLAS_CORETYPE"] = choice
    elif platform.machine() in ("x86_64", "AMD64") and _has_avx512():
        os.environ["OPENBLAS_CORETYPE"] = KERNEL


pin_kernel()
