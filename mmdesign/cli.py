"""mmdesign: fault-tolerant multimodel control, from a YAML spec to verified embedded C.

Each verb runs the pipeline's stages (spec -> model -> design -> reference -> codegen -> build ->
verify) up to what it needs. Every path argument is checked before any work starts.

Exit status: 0 ok; 1 a bug; 2 invalid spec or arguments; 3 design infeasible or
uncertified, or an identified or linearised model refused; 4 verification failed.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .errors import MmdesignError, UsageError


def _spec(path: str, precision: str | None = None, siso: str | None = None):
    """The spec at ``path``; ``siso`` names what the verb does, which a MIMO spec does not have yet
    (refused, exit 3: mmdesign.spec.require_siso)."""
    import dataclasses

    from .spec import load_spec, require_siso

    spec = load_spec(path)
    if siso is not None:
        require_siso(spec, siso)
    return dataclasses.replace(spec, precision=precision) if precision else spec


def _design(spec, args: argparse.Namespace | None = None, index: int = 0):
    """The design of ``spec``: read from ``--design`` when given (its spec SHA-256 must match), else
    designed; a gated design whose detector misses its own scenarios' faults is refused unless
    ``--force``."""
    from .calibrate import calibration_plant
    from .design.artifact import load_design
    from .detectability import check_detectable
    from .pipeline import design

    given = getattr(args, "design", None)
    if given:
        paths = given if isinstance(given, list) else [given]
        return load_design(paths[index], spec)
    d = design(spec)
    if d.detector is not None and spec.is_siso and not getattr(args, "force", False):
        check_detectable(d, d.detector, calibration_plant(spec))
    return d


def _gated_spec(spec, mode: str):
    """The spec to design for a run in ``mode``: gated runs need a calibrated detector."""
    import dataclasses

    return dataclasses.replace(spec, compensation="gated") if mode == "gated" and spec.compensation != "gated" \
        else spec


def _out_dir(args: argparse.Namespace, spec) -> Path:
    """--out, else generated/<name>/ (checked here: it is known only once the spec is read)."""
    from .outputs import check_output_dir

    if args.out:
        return Path(args.out)
    return check_output_dir(str(Path("generated") / spec.name), "--out (default)", make_parents=True)


def cmd_check(args: argparse.Namespace) -> int:
    from .lint import lint, warning_text

    spec = _spec(args.spec)
    warnings = lint(spec, Path(args.spec).read_text(encoding="utf-8"))
    for w in warnings:  # with --strict, the same lines as errors
        print(w.format(args.spec) if args.strict else warning_text(w, args.spec), file=sys.stderr)
    if warnings and args.strict:
        return 2
    print(f"{args.spec}: ok ({spec.name}: Nm = {spec.Nm}, orders {list(spec.orders)}, "
          f"{len(spec.scenarios)} scenario(s)" + (f", {len(warnings)} warning(s)" if warnings else "") + ")")
    return 0


def cmd_design(args: argparse.Namespace) -> int:
    from .design.artifact import design_json, summary
    from .outputs import atomic_file

    spec = _spec(args.spec)
    target = _out_dir(args, spec) / "design.json"
    d = _design(spec, args)
    with atomic_file(target) as tmp:
        tmp.write_text(design_json(d))
    print(summary(d))
    if spec.scenarios and not spec.is_siso:
        from .reference_mimo import simulate_mimo

        runs = {sc.name: simulate_mimo(d, sc, ftc=spec.compensation) for sc in spec.scenarios}
        _print_applied(d, {name: r.active for name, r in runs.items()}, spec.compensation, args.spec)
        _warn_undetected(d, runs, args.spec)
    elif spec.scenarios:
        from .reference import simulate

        _print_applied(d, {sc.name: simulate(d, sc, ftc=spec.compensation).active for sc in spec.scenarios},
                       spec.compensation, args.spec)
    print(f"wrote {target}")
    return 0


def _print_applied(d, actives: dict, mode: str, spec_path: str, shown: tuple[str, ...] | None = None) -> None:
    """Each controller's share of the applied samples (of the runs ``shown``, default all) on stdout,
    and on stderr one warning line per controller applied in none of ``actives``' runs."""
    import numpy as np

    from .switching import applied, chattering

    every = applied(d.mm.Nm, actives)
    this = applied(d.mm.Nm, {k: actives[k] for k in (shown or tuple(actives))})
    sup = d.spec.supervisor
    unit = f" {d.spec.units.u}" if d.spec.units.is_given("u") else ""
    runs = this.runs[0] if len(this.runs) == 1 else f"{len(this.runs)} scenarios"
    shares = ", ".join(f"{i} {100 * s:.1f}%" for i, s in enumerate(this.shares))
    print(f"applied controller ({sup.criterion} rule, transfer {sup.transfer}, compensation {mode}), share of the "
          f"{this.samples} samples of {runs}: {shares}; {this.switches} switch{'es' if this.switches != 1 else ''}")
    for name, a in actives.items():
        switches = int(np.count_nonzero(np.diff(np.asarray(a, dtype=int))))
        if chattering(switches, len(a)):
            print(f"warning: the supervisor switched {switches} times in the {len(a)} samples of {name} "
                  f"(compensation {mode}): the operating point sits on a zone boundary; raise "
                  f"supervisor.hysteresis (now {sup.hysteresis:g}) or supervisor.dwell (now {sup.dwell})",
                  file=sys.stderr)
    for i in every.never:
        label = d.spec.partial_models[i].label(i)
        print(f"warning: controller {i} ({label}) is never applied in any scenario of {spec_path} "
              f"({', '.join(every.runs)}; compensation {mode}): the operating point never reaches its zone "
              f"(center {_center(d.mm.centers[i])}{unit}) or the {sup.criterion} rule never "
              "selects it", file=sys.stderr)


def _warn_undetected(d, runs: dict, spec_path: str) -> None:
    """Gated MIMO: one warning line per scenario fault j that its own run never sets bit j for. The
    calibrated drift nu absorbs the fault-free model error (the observer's transient after a reference
    change that ``detector.settle`` does not cover), and a fault below it is silently never compensated."""
    import numpy as np

    if d.spec.compensation != "gated" or not isinstance(d.detector, tuple):
        return
    for sc in d.spec.scenarios:
        r = runs[sc.name]
        if sc.fault is None or r.detected is None:
            continue
        f = np.asarray(sc.fault_signal(), dtype=float).reshape(len(r.detected), -1)
        mask = np.asarray(r.detected, dtype=int)
        for j, det in enumerate(d.detector):
            if np.any(f[:, j] != 0) and not np.any(mask & (1 << j)):
                print(f"warning: the detector of fault {j} never reports the fault of scenario {sc.name} "
                      f"(largest |f_{j}| = {np.max(np.abs(f[:, j])):.4g}; CUSUM drift nu = {det.nu:.4g}, of which model "
                      f"error {det.nu_model:.3g}), so gated compensation never compensates it; raise "
                      f"detector.settle (now {det.settle}) beyond the observer's transient after a reference change, "
                      "or use compensation: always", file=sys.stderr)


def _center(c) -> str:
    """An activation center: a number, or a point of R^m as [c_1, ..., c_m] (MIMO)."""
    import numpy as np

    return f"{c:g}" if np.ndim(c) == 0 else "[" + ", ".join(f"{x:g}" for x in c) + "]"


def _scenario(spec, name: str | None):
    if not spec.scenarios:
        raise UsageError(f"{spec.source}: the spec has no scenarios; add one under 'scenarios'")
    if name is None:
        return spec.scenarios[0]
    try:
        return spec.scenario(name)
    except KeyError:
        names = ", ".join(s.name for s in spec.scenarios)
        raise UsageError(f"--scenario: no scenario '{name}' in {spec.source}, expected one of {names}") from None


def _mode(args: argparse.Namespace, spec) -> str:
    """The compensation mode of a run: --compensation, --no-ftc (off), else the spec's (as _init)."""
    if getattr(args, "compensation", None):
        return args.compensation
    return "off" if getattr(args, "no_ftc", False) else spec.compensation


def cmd_simulate(args: argparse.Namespace) -> int:
    from .outputs import atomic_file, size_text
    from .plots import plot_run

    spec = _spec(args.spec)
    scenario = _scenario(spec, args.scenario)
    mode = _mode(args, spec)
    if not spec.is_siso:
        return _simulate_mimo(args, spec, scenario, mode)
    d = _design(_gated_spec(spec, mode), args)
    if mode == "gated" and d.detector is None:
        raise UsageError(f"--compensation gated: the design in {args.design} has no detector (its spec is not "
                         "compensation: gated); run without --design, or design a gated spec")
    plant = _plant(args, spec)
    run = _runner(args.backend, d, plant)
    main = run(scenario, mode)
    with atomic_file(Path(args.out)) as tmp:
        main.write_csv(tmp)
    size = f", {size_text(Path(args.out).stat().st_size)}" if scenario.steps > CSV_ROWS_LARGE else ""
    print(f"wrote {args.out} ({scenario.steps} samples{size}, backend {args.backend}, compensation {mode}"
          + (" (the spec's)" if mode == spec.compensation else "") + ")")
    actives = {scenario.name: main.active}
    if len(set(main.active.tolist())) < d.mm.Nm:  # warn only about a controller no scenario applies
        actives.update({sc.name: run(sc, mode).active for sc in spec.scenarios if sc.name != scenario.name})
    _print_applied(d, actives, mode, args.spec, shown=(scenario.name,))
    if args.plot:
        other_mode = _other_mode(mode, spec)
        other = run(scenario, other_mode)
        with atomic_file(Path(args.plot)) as tmp:
            image = tmp.with_suffix(Path(args.plot).suffix.lower())  # matplotlib takes the format from it
            plot_run(main, other, image, f"{spec.name}: {scenario.name}", d.mm.n,
                     plant_states=plant.state_names if plant is not None else None,
                     labels=(f"compensation {mode}", f"compensation {other_mode}"), spec=spec)
            image.replace(tmp)
        print(f"wrote {args.plot}")
    return 0


def _simulate_mimo(args: argparse.Namespace, spec, scenario, mode: str) -> int:
    """``simulate`` of a MIMO spec: the Python reference (mmdesign.reference_mimo) or the generated MIMO C
    (mmdesign.verify_mimo) into the CSV, against the multimodel or ``--plant``'s MIMO plant: section;
    ``--plot`` draws it beside the run in the other compensation mode, as for a SISO spec."""
    import csv

    from .outputs import atomic_file
    from .reference_mimo import simulate_mimo

    plant = None
    if getattr(args, "plant", None):
        from .plant import MimoNonlinearPlant, NonlinearPlant

        plant = MimoNonlinearPlant(NonlinearPlant(_plant_spec_of(args.plant, spec, args.spec), spec.sampling_time))
    d = _design(_gated_spec(spec, mode), args)
    if args.backend == "python":
        simulate_run = simulate_mimo
    else:
        from .verify_mimo import simulate_mimo_c as simulate_run
    run = simulate_run(d, scenario, ftc=mode, plant=plant)
    cols = run.columns()
    with atomic_file(Path(args.out)) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for r in range(run.steps):
                w.writerow([int(v[r]) if name in ("k", "active", "detected") else repr(float(v[r]))
                            for name, v in cols.items()])
    print(f"wrote {args.out} ({scenario.steps} samples, backend {args.backend}, compensation {mode}"
          + (" (the spec's)" if mode == spec.compensation else "") + ")")
    if args.plot:
        from .plots_mimo import plot_mimo_run

        other_mode = _other_mode(mode, spec)
        other = simulate_run(d, scenario, ftc=other_mode, plant=plant)
        with atomic_file(Path(args.plot)) as tmp:
            image = tmp.with_suffix(Path(args.plot).suffix.lower())  # matplotlib takes the format from it
            plot_mimo_run(run, other, image, f"{spec.name}: {scenario.name}", spec,
                          labels=(f"compensation {mode}", f"compensation {other_mode}"))
            image.replace(tmp)
        print(f"wrote {args.plot}")
    return 0


def _other_mode(mode: str, spec) -> str:
    """The compensation mode a plot draws beside ``mode``: off, or the spec's own when the run is off."""
    return "off" if mode != "off" else ("always" if spec.compensation == "off" else spec.compensation)


CSV_ROWS_LARGE = 100_000
"""A CSV of more rows than this says its size when written."""


def _runner(backend: str, d, plant=None):
    from .reference import simulate

    if backend == "python":
        return lambda sc, ftc: simulate(d, sc, ftc=ftc, plant=plant)
    from .build import compiled_controller
    from .reference import simulate_with

    lib = compiled_controller(d)
    return lambda sc, ftc: simulate_with(lib, d, sc, ftc=ftc, plant=plant)


def _plant(args: argparse.Namespace, spec):
    """``--plant PLANT_SPEC``: the nonlinear plant of that spec's ``plant:`` section, sampled at SPEC's T."""
    if not getattr(args, "plant", None):
        return None
    return _plant_of(args.plant, spec, args.spec)


def _plant_of(plant_path: str, spec, spec_path: str):
    """The ``plant:`` section of the spec at ``plant_path`` as the plant of ``spec``'s controller."""
    from .plant import NonlinearPlant

    return NonlinearPlant(_plant_spec_of(plant_path, spec, spec_path), spec.sampling_time)


def _plant_spec_of(plant_path: str, spec, spec_path: str):
    """The ``plant:`` section of the spec at ``plant_path``, checked against ``spec``'s sampling time."""
    pspec = _spec(plant_path)
    if pspec.plant is None:
        raise UsageError(f"--plant: {plant_path} has no plant: section")
    if pspec.sampling_time != spec.sampling_time:
        raise UsageError(f"--plant: {plant_path} has sampling_time {pspec.sampling_time:g} s where {spec_path} "
                         f"has {spec.sampling_time:g} s; the plant is integrated over the controller's T")
    sizes = (len(pspec.plant.inputs), len(pspec.plant.outputs))
    if sizes != (spec.inputs, spec.outputs):
        raise UsageError(f"--plant: the plant: section of {plant_path} has {sizes[0]} input(s) and {sizes[1]} "
                         f"output(s) where {spec_path} has m = {spec.inputs} and p = {spec.outputs}; expected a "
                         "plant with the controller's inputs and measured outputs")
    return pspec.plant


def _with_prefix(spec, prefix: str):
    """The spec with its C symbol prefix (its name) replaced by ``--prefix``, checked as a spec's
    name is."""
    import dataclasses

    from .spec import NAME_EXPECTED, name_problem

    problem = name_problem(prefix)
    if problem is not None:
        raise UsageError(f"--prefix: {problem}, expected {NAME_EXPECTED}")
    return dataclasses.replace(spec, name=prefix)


def cmd_generate(args: argparse.Namespace) -> int:
    from .pipeline import generate

    from .outputs import check_replaceable

    spec = _spec(args.spec, args.precision)
    out = _out_dir(args, spec)
    check_replaceable(out, "--out" if args.out else "--out (default)")
    if args.prefix is not None:
        spec = _with_prefix(spec, args.prefix)
    report = generate(spec, out, verify=not args.no_verify, force=args.force,
                      firmware=Path(args.firmware) if args.firmware else None)
    print(report)
    return 0


def cmd_fmu(args: argparse.Namespace) -> int:
    from .fmu import export_fmu

    spec = _spec(args.spec, args.precision)
    out = Path(args.out) if args.out else Path("generated") / spec.name / f"{spec.name}.fmu"
    print(export_fmu(_design(spec), out, fmi=args.fmi))
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    from .verify import verify_spec

    spec = _spec(args.spec, args.precision)
    if spec.is_siso:
        report = verify_spec(_design(spec, args), plant=_plant(args, spec))
    else:
        from .verify_mimo import verify_mimo

        plant = None
        if getattr(args, "plant", None):  # the MIMO plant: section (mmdesign.plant.MimoNonlinearPlant)
            from .plant import MimoNonlinearPlant, NonlinearPlant

            plant = MimoNonlinearPlant(NonlinearPlant(_plant_spec_of(args.plant, spec, args.spec), spec.sampling_time))
        report = verify_mimo(_design(spec, args), plant=plant)
    print(report.text())
    if args.junit:
        from .junit import Suite, write_junit

        write_junit(Path(args.junit), [Suite(report, spec.precision, source=args.spec)])
        print(f"wrote {args.junit}")
    return 0 if report.ok else 4


def cmd_schema(args: argparse.Namespace) -> int:
    """The JSON Schema of a spec, from the key registry (the same text as mmdesign/spec.schema.json)."""
    from .keys import schema_text

    if not args.out:
        sys.stdout.write(schema_text())
        return 0
    from .outputs import atomic_file

    with atomic_file(Path(args.out)) as tmp:
        tmp.write_text(schema_text(), encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


def cmd_campaign(args: argparse.Namespace) -> int:
    """The multimodel campaign for specs without a plant, the off/always/gated one on a nonlinear plant;
    with --runs N, the Monte Carlo campaign into --out DIR (mmdesign.campaign_command)."""
    import dataclasses

    from .outputs import check_output_dir, check_output_file

    from . import campaign_mimo_command as mimo

    specs = [_spec(path) for path in args.spec]
    mimo.check_kinds(args.spec, specs, args)
    if args.out is None:
        args.out = mimo.default_out(specs, args.runs)
        if args.out is None:
            raise UsageError("--out: --runs writes a folder (results.csv, summary.md, figures), expected --out DIR")
    if args.runs is not None:  # the Monte Carlo campaign: --out is a folder
        from .campaign_command import run

        if Path(args.out).suffix.lower() in (".md", ".csv", ".json", ".html", ".txt", ".png", ".svg", ".pdf"):
            raise UsageError(f"--out {args.out}: --runs writes a folder (results.csv, summary.md, figures), "
                             "expected --out DIR")
        check_output_dir(args.out, "--out")
        return run(args, _plant_spec_of, lambda spec: _design(spec, args, 0))
    check_output_file(args.out, "--out")  # the scenario report: a file
    if Path(args.out).suffix.lower() != ".md":  # a bare name would be written as a file without extension
        raise UsageError(f"--out {args.out}: the scenario report is Markdown, expected --out FILE.md "
                         "(a folder is for the Monte Carlo campaign, with --runs N)")
    if not specs[0].is_siso:
        return mimo.run(args, args.spec, specs, lambda spec, i: _design(spec, args, i), _plant_spec_of)
    locked = [(path, _spec(path)) for path in (getattr(args, "locked_in", None) or ())]  # refused before any run
    before_dir = Path(args.before) if getattr(args, "before", None) else None
    if before_dir is not None and not (locked and before_dir.is_dir()):
        raise UsageError(f"--before {before_dir}: " + ("is not a folder, expected a folder of specs as shipped before"
                                                         if locked else "goes with --locked-in SPEC ..."))
    before = {s.name: (p, _spec(str(p))) for _, s in locked
              for p in ([before_dir / f"{s.name}.yaml"] if before_dir is not None else []) if p.is_file()}
    missing = [f for f in (args.studies or ()) if not (Path(f) / "summary.md").is_file()]
    if missing:
        raise UsageError(f"--studies: {missing[0]} has no summary.md, expected a folder written by "
                         "campaign --runs N --out DIR")

    from .campaign import plant_cases, plant_report_markdown, report_markdown, run_campaign, run_plant_campaign
    from .outputs import atomic_file

    plots = Path(args.plots) if args.plots else None
    out = Path(args.out)
    prefix = Path(os.path.relpath(plots, out.parent)).as_posix() if plots is not None else None
    if args.design and len(args.design) != len(args.spec):
        raise UsageError(f"--design: given {len(args.design)} time(s) for {len(args.spec)} spec(s); give one "
                         "--design per spec, in the same order, or none")
    from .campaign_baseline import before_spec, compare_cases, compare_plant_cases, locked_in, supervisor_text
    from .pipeline import design

    locked_names = {s.name for _, s in locked}

    def against(spec) -> tuple[object, str]:
        """The locked-in loop the tables above are run with too (see campaign_baseline), and what it is."""
        old = before.get(spec.name)
        return before_spec(spec, old[1] if old else None), (
            f"`{old[0].as_posix()}`, supervisor `{supervisor_text(old[1])}`" if old
            else f"the spec with supervisor `{supervisor_text(locked_in(spec))}`")

    results, parts, cases = [], [], []
    for i, path in enumerate(args.spec):
        spec = _spec(path)
        span = max((abs(v) for sc in spec.scenarios[:1] for _, v in sc.reference), default=0.0) or 1.0
        if not args.plant and spec.plant is None:
            results += (now := run_campaign(_design(spec, args, i), plots))
            if spec.name in locked_names:
                old, what = against(spec)
                cases.append((spec.name, f"After: `{path}`. Before: {what}.",
                              compare_cases(run_campaign(design(old)), now, span)))
            continue
        plant = _plant_of(args.plant or path, spec, path)
        if spec.compensation != "gated":  # the comparison needs a calibrated detector
            spec = dataclasses.replace(spec, compensation="gated")
        d = _design(spec, args, i)
        if d.detector is None:
            raise UsageError(f"--design: {args.design[i]} has no detector; the off/always/gated campaign needs "
                             "a gated design")
        rows = run_plant_campaign(d, plant, plots)
        parts.append(plant_report_markdown(rows, spec, prefix))
        if spec.name in locked_names:
            old, what = against(spec)
            old = dataclasses.replace(old, compensation="gated")
            span = max(abs(v) for sc in plant_cases(spec) for _, v in sc.reference)
            cases.append((f"{spec.name} on its nonlinear plant", f"After: `{path}`. Before: {what}.",
                          [dataclasses.replace(r, spec=spec.name)
                           for r in compare_plant_cases(run_plant_campaign(design(old), plant), rows, span)]))
        for r in rows:
            delay = "-" if r.delay is None else r.delay
            print(f"{spec.name:>12} {r.case:<14} {r.mode:<7} RMS " + " ".join(f"{v:.3f}" for v in r.rms.values())
                  + f"  after {r.rms_fault:.3f}  delay {delay}  false alarms {r.false_alarms}  switches {r.switches:.3g}  "
                  f"on dominant {100 * r.dominant_share:.0f}%")
    text = report_markdown(results, prefix) if results else "# Fault-scenario campaign\n"
    text = "\n".join([text] + parts)
    if locked:
        from .campaign_baseline import compare, markdown

        rows, sups = [], {}
        for path, spec in locked:
            old = before.get(spec.name)
            rows += compare(spec, _plant_of(path, spec, path) if spec.plant is not None else None,
                            old[1] if old else None)
            sups[spec.name] = (f"After: `{path}`, supervisor `{supervisor_text(spec)}`. Before: "
                               + (f"`{old[0].as_posix()}`, supervisor `{supervisor_text(old[1])}`." if old
                                  else f"the same spec with supervisor `{supervisor_text(locked_in(spec))}`."))
        text = text.rstrip("\n") + "\n\n" + markdown(rows, sups)
        for r in rows:
            if r.worse():
                print(f"{r.spec:>12} {r.scenario:<16} {r.plant:<10} {r.mode:<7} worse than locked-in: "
                      + ", ".join(r.worse()))
    if cases:
        from .campaign_baseline import cases_markdown

        text = text.rstrip("\n") + "\n\n" + cases_markdown(cases)
        for _, _, rows in cases:
            for r in (r for r in rows if r.worse()):
                print(f"{r.spec:>12} {r.case:<26} {r.mode:<7} compensation worse than locked-in: "
                      + ", ".join(r.worse()))
    if args.studies:
        from .campaign_report import studies_markdown

        text = text.rstrip("\n") + "\n\n" + studies_markdown([Path(f) for f in args.studies], out.parent)
    with atomic_file(out) as tmp:
        tmp.write_text(text.rstrip("\n") + "\n")
    worse = [r for r in results if r.rms_ftc > r.rms_nominal]
    for r in results:
        print(f"{r.spec:>12} {r.case:<26} RMS ftc {r.rms_ftc:.3g}  no ftc {r.rms_nominal:.3g}  "
              f"peak {r.peak_ftc:.3g} / {r.peak_nominal:.3g}  f-hat RMS {r.f_hat_rms:.3g}  switches {r.switches}  "
              f"on dominant {100 * r.dominant_share:.0f}%")
    print(f"wrote {out}" + (f"; compensation worse in {len(worse)} case(s)" if worse else ""))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from .outputs import atomic_file
    from .report import render_report

    spec = _spec(args.spec)
    out = Path(args.out) if args.out else Path("generated") / spec.name / "report.html"
    html = render_report(_design(spec, args), firmware=Path(args.firmware) if args.firmware else None)
    with atomic_file(out) as tmp:
        tmp.write_text(html, encoding="utf-8")
    print(f"wrote {out} ({len(html.encode()) / 1024:.0f} kB, self-contained)")
    return 0


def _new_name(args: argparse.Namespace) -> str | None:
    """The written spec's name: --name, else the --out file's stem when it is a valid spec name."""
    import keyword
    import re

    from .spec import C_KEYWORDS, MAX_NAME

    def valid(s: str) -> bool:
        return bool(re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", s)) and len(s) <= MAX_NAME and \
            s not in C_KEYWORDS and not keyword.iskeyword(s)

    if args.name is not None:
        if not valid(args.name):
            raise UsageError(f"--name: '{args.name}' is not a C identifier of at most {MAX_NAME} characters "
                             "that is not a keyword")
        return args.name
    stem = Path(args.out).stem if args.out else ""
    return stem if valid(stem) else None


def cmd_identify(args: argparse.Namespace) -> int:
    from .capture import captured, summary
    from .errors import ModelRefused
    from .identify.command import identify_spec
    from .identify.record import write_record
    from .identify.report import plot_fit
    from .identify.report import report as fit_report
    from .outputs import atomic_file

    spec = _spec(args.spec)  # a MIMO spec too (issue 19: one model per center, B n_i x m, C p x n_i)

    def plot(ident, note: str = "") -> None:
        with atomic_file(Path(args.plot)) as tmp:
            image = tmp.with_suffix(Path(args.plot).suffix.lower())  # matplotlib takes the format from it
            plot_fit(ident, image, f"{spec.name}: identification{note}", spec.sampling_time, spec.units)
            image.replace(tmp)
        print(f"wrote {args.plot}" + (" (marked failed)" if note else ""))

    try:
        with captured(args.verbose) as solver:
            new, ident, record = identify_spec(spec, Path(args.spec).read_text(encoding="utf-8"), data=args.data,
                                               excite_plant=args.excite, name=_new_name(args), label=args.spec)
    except ModelRefused as exc:
        ident = getattr(exc, "identified", None)
        if args.plot and ident is not None:
            plot(ident, f" FAILED: model refused\nIPOPT {ident.status}")
        line = summary(solver.text)
        if line and not args.verbose:
            exc.args = (f"{exc.args[0]}\nsolver output (--verbose shows it all): {line}",)
        raise
    print(fit_report(ident))
    if args.record:
        with atomic_file(Path(args.record)) as tmp:
            what = ("u: input applied over [t, t + T); y: output measured at t" if not record.mimo else
                    f"u_0 .. u_{record.m - 1}: the inputs applied over [t, t + T); y_0 .. y_{record.p - 1}: the "
                    "outputs measured at t")
            write_record(record, tmp, spec.sampling_time,
                         [f"input/output record of {Path(args.spec).name}: {record.source}",
                          f"k: sample; t: time in s (T = {spec.sampling_time:g} s); {what}"])
        print(f"wrote {args.record}")
    if args.plot:
        plot(ident)
    with atomic_file(Path(args.out)) as tmp:
        tmp.write_text(new, encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


def cmd_linearize(args: argparse.Namespace) -> int:
    from .capture import captured, summary
    from .errors import ModelRefused
    from .linearize import linearize_spec, report
    from .outputs import atomic_file

    spec = _spec(args.spec)  # a MIMO plant too (issue 19: m-vector centers, matrix Jacobians)
    try:
        with captured(args.verbose) as solver:
            new, models = linearize_spec(spec, Path(args.spec).read_text(encoding="utf-8"), args.max_offset,
                                         _new_name(args), label=args.spec)
    except ModelRefused as exc:
        line = summary(solver.text)
        if line and not args.verbose:
            exc.args = (f"{exc.args[0]}\nsolver output (--verbose shows it all): {line}",)
        raise
    if solver.text.strip() and not args.verbose:
        print(f"mmdesign: the solver printed {len(solver.text.splitlines())} line(s), e.g. "
              f"'{summary(solver.text)}' (--verbose shows them)", file=sys.stderr)
    print(report(models))
    if args.out:
        with atomic_file(Path(args.out)) as tmp:
            tmp.write_text(new, encoding="utf-8")
        print(f"wrote {args.out}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``mmdesign VERB: error: ...; usage: ...``, exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        usage = " ".join(self.format_usage().split())
        self.exit(2, f"{self.prog}: error: {message}; {usage} (see {self.prog} --help)\n")


PATH_KINDS = ("input", "output", "report", "folder", "design", "figure")
FIGURE_SUFFIXES = (".png", ".svg", ".pdf")  # what --plot writes, chosen by the file name
"""What a path argument must be: an existing file to read, a file to write, a file to write whose
missing parent folders are made (a CI report), a folder to write, or a design.json (or a folder
holding one) to read, or a figure to write (its suffix names the format: FIGURE_SUFFIXES)."""


def _path(c: argparse.ArgumentParser, *names: str, kind: str, **kw) -> None:
    """Add a path argument and record its kind; :func:`check_paths` checks it before any work."""
    assert kind in PATH_KINDS
    action = c.add_argument(*names, **kw)
    kinds = dict(c.get_default("path_kinds") or {})
    kinds[action.dest] = (action.option_strings[-1] if action.option_strings else action.metavar or action.dest,
                          kind)
    c.set_defaults(path_kinds=kinds)


def check_paths(args: argparse.Namespace) -> None:
    """Every path argument of the parsed command, checked by kind (UsageError, one line)."""
    from .outputs import check_input_file, check_output_dir, check_output_file

    for dest, (flag, kind) in (getattr(args, "path_kinds", None) or {}).items():
        for value in _values(args, dest):
            if kind == "input":
                check_input_file(value, flag)
            elif kind in ("output", "report", "figure"):
                check_output_file(value, flag, make_parents=kind == "report")
                if kind == "figure" and Path(value).suffix.lower() not in FIGURE_SUFFIXES:
                    raise UsageError(f"{flag}: {value} has no figure suffix, expected a file name ending in "
                                     + ", ".join(FIGURE_SUFFIXES))
            elif kind == "folder":
                check_output_dir(value, flag)
            else:
                target = Path(value) / "design.json" if Path(value).is_dir() else Path(value)
                check_input_file(str(target), flag)
    check_no_overwrite(args)


def _values(args: argparse.Namespace, dest: str) -> list[str]:
    values = getattr(args, dest, None)
    return [v for v in (values if isinstance(values, list) else [values]) if isinstance(v, str)]


def check_no_overwrite(args: argparse.Namespace) -> None:
    """No output path may be one of the command's inputs: ``simulate spec.yaml --out spec.yaml`` would
    replace the spec with a CSV (UsageError, one line). A folder that ``generate`` replaces whole is
    checked by mmdesign.outputs.check_replaceable."""
    kinds = getattr(args, "path_kinds", None) or {}
    inputs = _values(args, "spec")
    for dest, (_flag, kind) in kinds.items():
        if kind in ("input", "design"):
            inputs += _values(args, dest)
    read = [(v, Path(v).resolve()) for v in inputs]
    for dest, (flag, kind) in kinds.items():
        if kind not in ("output", "report", "folder", "figure"):
            continue
        for value in _values(args, dest):
            out = Path(value).resolve()
            for name, path in read:
                if path == out:
                    raise UsageError(f"{flag}: {value} is also an input of this command ({name}), "
                                     "expected another path: it would be overwritten")


def build_parser() -> argparse.ArgumentParser:
    from .version import __version__

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--quiet", action="store_true", help="no progress bars (shown only on a terminal)")
    common.add_argument("--verbose", action="store_true",
                        help="show the solvers' own output (IPOPT, CasADi), captured otherwise")
    p = _Parser(prog="mmdesign", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"mmdesign {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def verb(name: str, **kw) -> argparse.ArgumentParser:
        return sub.add_parser(name, parents=[common], **kw)

    def design_arg(c: argparse.ArgumentParser, many: bool = False) -> None:
        _path(c, "--design", kind="design", metavar="DIR_OR_design.json", action="append" if many else "store",
              help="reuse this design.json (refused when its spec SHA-256 is not this spec's)"
                   + ("; once per spec, in order" if many else ""))

    def force_arg(c: argparse.ArgumentParser) -> None:
        c.add_argument("--force", action="store_true",
                       help="accept a gated design whose detector cannot detect its own scenarios' faults")

    def reuse_args(c: argparse.ArgumentParser, many: bool = False) -> None:
        """--design and --force: the verbs that take a design, or make one."""
        design_arg(c, many)
        force_arg(c)

    def plant_arg(c: argparse.ArgumentParser) -> None:
        _path(c, "--plant", kind="input", metavar="PLANT_SPEC.yaml",
              help="run against the plant: section of this spec instead of the multimodel")

    c = verb("check", help="validate a spec; warn about what the tool can tell is wrong")
    c.add_argument("spec")
    c.add_argument("--strict", action="store_true", help="warnings are errors (exit 2)")
    c.set_defaults(func=cmd_check)
    c = verb("schema", help="write the JSON Schema of a spec (draft 2020-12), for editors")
    _path(c, "--out", kind="report", metavar="FILE.json", help="write it to FILE (default: standard output)")
    c.set_defaults(func=cmd_schema)
    c = verb("design", help="design and certify; write DIR/design.json")
    c.add_argument("spec")
    _path(c, "--out", kind="folder", metavar="DIR", help="output folder (default generated/<name>/)")
    force_arg(c)
    c.set_defaults(func=cmd_design)
    c = verb("simulate", help="closed-loop run of one scenario to CSV (and PNG)")
    c.add_argument("spec")
    c.add_argument("--scenario", metavar="NAME", help="scenario name (default: the first)")
    mode = c.add_mutually_exclusive_group()
    mode.add_argument("--compensation", choices=("off", "always", "gated"),
                      help="compensation mode (default: the spec's compensation, as the generated _init starts)")
    mode.add_argument("--no-ftc", action="store_true", help="the same as --compensation off")
    _path(c, "--out", kind="output", metavar="FILE.csv", required=True)
    _path(c, "--plot", kind="figure", metavar="FILE.png|svg|pdf")
    c.add_argument("--backend", choices=("python", "c"), default="python",
                   help="controller that runs: the Python reference or the generated C")
    plant_arg(c)
    reuse_args(c)
    c.set_defaults(func=cmd_simulate)
    c = verb("generate", help="design, render, compile and verify C into DIR")
    c.add_argument("spec")
    _path(c, "--out", kind="folder", metavar="DIR", help="output folder (default generated/<name>/)")
    c.add_argument("--no-verify", action="store_true", help="skip the closed-loop verification")
    c.add_argument("--precision", choices=("double", "float"), help="override the spec's precision")
    c.add_argument("--prefix", metavar="NAME", help="C symbol prefix (default: the spec's name), e.g. to link "
                   "the float and double builds of one spec into one image")
    _path(c, "--firmware", kind="input", metavar="FILE.json",
          help="firmware figures for the design report (docs/firmware.json)")
    force_arg(c)
    c.set_defaults(func=cmd_generate)
    c = verb("fmu", help="package the controller as a co-simulation FMU, verified through FMPy")
    c.add_argument("spec")
    _path(c, "--out", kind="output", metavar="NAME.fmu", help="the FMU (default generated/<name>/<name>.fmu)")
    c.add_argument("--precision", choices=("double", "float"), help="override the spec's precision")
    c.add_argument("--fmi", choices=("2", "3"), default="2", help="FMI version (default 2, i.e. 2.0)")
    c.set_defaults(func=cmd_fmu)
    c = verb("campaign", help="fault-scenario campaign with and without compensation; with --runs, the Monte "
                              "Carlo campaign over the plant's uncertainty")
    c.add_argument("spec", nargs="+")
    c.add_argument("--out", metavar="FILE.md|DIR",
                   help="a .md file: the scenario report (default docs/campaign.md, docs/campaign_mimo.md for MIMO "
                        "specs); a folder: the Monte Carlo campaign's results.csv, summary.md and figures (with --runs)")
    _path(c, "--plots", kind="folder", metavar="DIR", help="one PNG per case in DIR")
    _path(c, "--plant", kind="input", metavar="PLANT_SPEC.yaml",
          help="run every listed spec's off/always/gated campaign against the plant: section of this spec "
               "(a spec that has its own plant: section runs against it by default)")
    reuse_args(c, many=True)
    c.add_argument("--runs", type=int, metavar="N", help="Monte Carlo: drawn plants and noise seeds per scenario and mode")
    c.add_argument("--seed", type=int, default=0, metavar="S", help="Monte Carlo: the campaign's seed (default 0)")
    c.add_argument("--modes", nargs="+", metavar="MODE", help="Monte Carlo: some of off, always, gated (default all)")
    c.add_argument("--workers", type=int, metavar="W", help="Monte Carlo: a local Dask cluster of W processes")
    c.add_argument("--scheduler", metavar="ADDRESS", help="Monte Carlo: the Dask scheduler of an existing cluster")
    c.add_argument("--chunk", type=int, default=0, metavar="RUNS", help="Monte Carlo: runs per task (default: about "
                                                                         "8 tasks per worker)")
    c.add_argument("--rk-tolerance", type=float, default=1e-6, metavar="REL",
                   help="Monte Carlo: largest RK4 - CVODES output difference, relative to the reference's span "
                        "(default 1e-6)")
    c.add_argument("--studies", nargs="+", metavar="DIR", help="with --out FILE.md: append the Monte Carlo studies "
                                                               "of these folders (their summary.md)")
    _path(c, "--locked-in", kind="input", nargs="+", metavar="SPEC", dest="locked_in",
          help="with --out FILE.md: add the table 'Supervisor: before and after', every scenario of these "
               "specs with their supervisor and with the locked-in one it replaced (on their plant: too)")
    c.add_argument("--before", metavar="DIR",
                   help="with --locked-in: DIR/<name>.yaml is spec <name> as shipped before (its models, controller "
                        "and supervisor), run on today's scenarios; default: the spec with the locked-in supervisor")
    c.set_defaults(func=cmd_campaign)
    c = verb("verify", help="C against the Python reference on every scenario (exit 4 on mismatch)")
    c.add_argument("spec")
    c.add_argument("--precision", choices=("double", "float"), help="override the spec's precision")
    plant_arg(c)
    _path(c, "--junit", kind="report", metavar="FILE.xml",
          help="also write JUnit XML for CI: one test case <spec>.<scenario>.<mode> per run")
    reuse_args(c)
    c.set_defaults(func=cmd_verify)
    c = verb("identify", help="fit the partial models by output error; write a complete spec "
                              "(exit 3 if the model is refused)")
    c.add_argument("spec")
    src = c.add_mutually_exclusive_group(required=True)
    _path(src, "--data", kind="input", metavar="FILE.csv",
          help="a recorded input/output CSV (columns k, t, u, y)")
    src.add_argument("--excite", action="store_true", help="record multi-level steps of the spec's plant: section")
    _path(c, "--out", kind="output", metavar="NEW_SPEC.yaml", required=True)
    c.add_argument("--name", help="the new spec's name (default: the --out file's stem, if a valid name)")
    _path(c, "--record", kind="output", metavar="FILE.csv", help="also write the record used (with --excite)")
    _path(c, "--plot", kind="figure", metavar="FILE.png|svg|pdf",
          help="measured against identified output (written, marked failed, also when the model is refused)")
    c.set_defaults(func=cmd_identify)
    c = verb("linearize", help="Jacobian linearisation of the plant: section at the centers, ZOH, each model "
                               "at its operating point (--max-offset: the offset-free form, exit 3 if it would "
                               "drop an offset above it)")
    c.add_argument("spec")
    _path(c, "--out", kind="output", metavar="NEW_SPEC.yaml", help="write the linearised spec")
    c.add_argument("--name", help="the new spec's name (default: the --out file's stem, if a valid name)")
    c.add_argument("--max-offset", type=float, default=None, metavar="Y",
                   help="write the paper's offset-free form instead of operating points, dropping output "
                        "offsets d_i = y_i* - G_i c_i up to Y (units of y); exit 3 above it")
    c.set_defaults(func=cmd_linearize)
    c = verb("report", help="one self-contained HTML design report for a reviewer")
    c.add_argument("spec")
    _path(c, "--out", kind="report", metavar="FILE.html", help="default generated/<name>/report.html")
    _path(c, "--firmware", kind="input", metavar="FILE.json",
          help="flash, RAM and stack measured by make firmware (docs/firmware.json)")
    reuse_args(c)
    c.set_defaults(func=cmd_report)
    return p


def main(argv: list[str] | None = None) -> int:
    from . import progress

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_paths(args)
        progress.configure(quiet=args.quiet)
        return int(args.func(args))
    except MmdesignError as exc:
        print(f"mmdesign: {exc}" if not hasattr(exc, "problems") else str(exc), file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print("mmdesign: interrupted; earlier outputs are unchanged", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `mmdesign design SPEC | head`: the reader left, nothing is wrong
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    finally:
        progress.configure(quiet=True)


if __name__ == "__main__":
    raise SystemExit(main())
