"""Which UIMO synthesis runs: ``observer.synthesis`` as given, or the choice of ``auto``.

``auto`` (the default) runs the paper's full LMIs (23)-(24) while they are fast and
``lmi_reduced`` above. The full LMIs have Nm^2 cones of size 2(n + 1), and their solve time
grows with the size measure Nm^2 (n + 1)^2; ``bench/synthesis_switch.py`` measures one solve of
each synthesis per size, and docs/benchmarks.md records the table. AUTO_LMI_MAX_SIZE is the
largest measured size below the first one whose full solve took more than 1 s on the 2-core
bench machine (441: 0.39 s; 484: 2.5 s; a ``decay_rate: max`` design bisects with about 15
solves).
"""
from __future__ import annotations

from ..model import Multimodel

AUTO_LMI_MAX_SIZE = 441
"""Largest Nm^2 (n + 1)^2 for which ``auto`` runs the full LMIs (docs/benchmarks.md)."""


def lmi_size(mm: Multimodel) -> int:
    """Nm^2 (n + 1)^2: the size measure of the full LMIs (Nm^2 cones of size 2 (n + 1))."""
    return mm.Nm * mm.Nm * (mm.n + 1) * (mm.n + 1)


def choose_synthesis(mm: Multimodel) -> tuple[str, str]:
    """(synthesis, why): the spec's ``observer.synthesis``, or the choice of ``auto``."""
    kind = mm.spec.observer.kind
    if kind != "uimo":  # the PI multiobservers have one synthesis each (design/pimo.py)
        return kind, f"observer.kind: {kind}"
    asked = mm.spec.observer.synthesis
    if asked != "auto":
        return asked, f"observer.synthesis: {asked}"
    size = lmi_size(mm)
    if size <= AUTO_LMI_MAX_SIZE:
        return "lmi", (f"auto: the full LMIs, size Nm^2 (n+1)^2 = {size} <= {AUTO_LMI_MAX_SIZE}, where they "
                       "are fast (docs/benchmarks.md)")
    return "lmi_reduced", (f"auto: the full LMIs would be slow at size Nm^2 (n+1)^2 = {size} > {AUTO_LMI_MAX_SIZE} "
                           "(docs/benchmarks.md); lmi_reduced certifies the same Theorem 1")
