"""``mmdesign identify``: a spec and a record in, the spec with identified partial models out."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from ..errors import ModelRefused, SpecError, UsageError
from ..plant.simulator import NonlinearPlant
from ..spec import parse_spec
from ..specwrite import Own, activation_text, own_problems, own_sections, partial_models_text, rewrite, without_overlay
from .fit import Identified, fit
from .record import Record, excite, read_record
from .report import check_identified, eigenvalue_text, fit_text, matrix_text, report, vector_text
from .settings import IdentificationSpec



def identify_spec(spec: Any, text: str, *, data: str | Path | None = None, excite_plant: bool = False,
                  name: str | None = None, label: str | None = None) -> tuple[str, Identified, Record]:
    """``mmdesign identify``: fit the partial models of ``spec`` and return the new spec's text.

    ``text`` is the source of ``spec``; the new spec is that text with ``partial_models``
    replaced (and ``name``, and ``activation`` when the centers are fitted), checked by
    :func:`mmdesign.spec.parse_spec`. Raises :class:`ModelRefused` (exit status 3) for a model
    above the NRMSE threshold or whose data missed the centers, and
    :class:`mmdesign.errors.UsageError` (exit status 2) for settings that do not fit the spec.
    """
    settings = spec.identification or IdentificationSpec()
    orders = settings.orders or spec.orders
    centers, sigma = spec.activation.centers, spec.activation.sigma
    src = label or spec.source
    if len(orders) != len(centers):
        raise UsageError(f"{src}: identification.orders has {len(orders)} entries for {len(centers)} activation "
                         "centers; give one order per center")
    if excite_plant:
        if spec.plant is None:
            raise UsageError(f"{src}: --excite needs a plant: section in the spec (or use --data FILE.csv)")
        plant = NonlinearPlant(spec.plant, spec.sampling_time)
        c = spec.controller
        record = excite(plant, settings.excite, (c.u_min, c.u_max), c.u_initial) if spec.is_siso else \
            excite(plant, settings.excite, (c.u_min, c.u_max), c.u_initial, spec.activation.center_matrix,
                   spec.activation.sigma_vector)
        how = "--excite"
    else:
        assert data is not None
        record = read_record(data, spec.sampling_time) if spec.is_siso else \
            read_record(data, spec.sampling_time, spec.inputs, spec.outputs)
        how = f"--data {Path(data).name}"
    initial = None
    if settings.initial == "spec":
        if tuple(orders) != tuple(spec.orders):
            raise UsageError(f"{src}: identification.initial is 'spec' but identification.orders {list(orders)} "
                             f"differ from the partial models' orders {list(spec.orders)}")
        initial = [(m.A, m.B, m.C) if spec.is_siso else (m.A, m.Bm, m.Cm) for m in spec.partial_models]
    if not spec.is_siso:  # MIMO (issue 19): centers as Nm m-vectors, sigma as m numbers
        centers, sigma = spec.activation.center_matrix, spec.activation.sigma_vector
    spec_offsets = None
    if initial is not None and not spec.is_siso:
        spec_offsets = [(m.a, m.c0) for m in spec.partial_models]
    ident = fit(record, orders, centers, sigma, settings, initial, spec_offsets)
    try:
        check_identified(ident, settings.nrmse_max)
    except ModelRefused as exc:
        exc.identified = ident  # the CLI still writes the requested plot, marked failed
        raise
    own = own_sections(text) if settings.spec else {}
    new = spec_text(ident, without_overlay(text), name, f"mmdesign identify {Path(src).name} {how}", spec.sha256,
                    settings.fit_centers, own)
    try:
        parse_spec(new, "<identified spec>")
    except SpecError as exc:
        mine = own_problems(exc, new, own, src) if own else None
        if mine is not None:  # the source's identification.spec is wrong for the identified models: exit 2
            raise mine from None
        raise ModelRefused("the identified spec does not validate:\n" + str(exc) + "\n" + report(ident)) from None
    return new, ident, record


def spec_text(ident: Identified, text: str, name: str | None, command: str, sha256: str,
              with_activation: bool, own: dict[str, Own] | None = None) -> str:
    """The source ``text`` with the identified partial models (and name, activation, and the sections
    ``own`` that the source's ``identification.spec`` gives the identified spec) in place."""
    f = ident.figures
    mimo = ident.record.mimo
    if mimo:
        comments = [f"partial model {i} (center {vector_text(c)}): eigenvalues {eigenvalue_text(m.eigenvalues)}, "
                    f"DC gain {matrix_text(m.dc_gain_matrix)}" for i, (m, c) in enumerate(zip(ident.models, ident.centers))]
    else:
        comments = [f"partial model {i} (center {c:.6g}): eigenvalues {eigenvalue_text(m.eigenvalues)}, DC gain "
                    f"{m.dc_gain:.6g}" for i, (m, c) in enumerate(zip(ident.models, ident.centers))]
    points = [(m.point[0], m.x0, m.point[1]) for m in ident.models if m.point is not None]
    entries = {"partial_models": partial_models_text([(m.A, m.B, m.C) for m in ident.models], comments, points=points,
                                                     head=f"identified by output error, orders "
                                                          f"{[len(m.A) for m in ident.models]}")}
    if name:
        entries["name"] = f"name: {name}\n"
    if with_activation:
        entries["activation"] = activation_text(ident.centers, ident.sigma, "fitted with the partial models")
    own = own or {}
    entries.update({n: o.text for n, o in own.items()})
    header = [
        f"written by `{command}`; every section but partial_models"
        + (", activation" if with_activation else "") + (" and name" if name else "") + " is the source's"
        + (f", {' and '.join(own)} as its identification.spec gives them." if own else "."),
        f"Source sha256 {sha256[:16]}; data: {ident.record.source}.",
    ]
    if mimo:
        header += [f"Validation NRMSE per output: {fit_text(ident)}.",
                   "Training input ranges: " + ", ".join(
                       f"u_{l} [{f[f'u_train_min_{l}']:.6g}, {f[f'u_train_max_{l}']:.6g}]"
                       for l in range(ident.record.m)) + "."]
    else:
        header.append(f"Validation NRMSE {f['nrmse_validation']:.4f}, RMSE {f['rmse_validation']:.4g}, peak error "
                      f"{f['peak_error']:.4g} at k = {int(f['peak_k'])}; training input range "
                      f"[{f['u_train_min']:.6g}, {f['u_train_max']:.6g}].")
    return rewrite(text, entries, header)
