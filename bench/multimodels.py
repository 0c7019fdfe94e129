"""Multimodels of the same reactor against its first-principles plant (issue 14): the three-way table.

Each multimodel of ``specs/reactor_plant.yaml``'s plant (linearised with operating points, the shipped
identified one, identified offset-free and with the paper's orders, offsets dropped) is scored

* on the validation part of the excitation record (``specs/data/reactor_excite.csv``): NRMSE of the
  multimodel's output, started at rest, with its operating points;
* in closed loop against the plant (the spec's gated compensation): a 35 K hold with 0.05 K noise and
  no fault, settled after 300 samples: the f-hat bias and the tracking RMS; a +3 K sensor step at
  k = 300, noise-free: max |f-hat - 3 K| from 50 samples after the step.

    .venv/bin/python bench/multimodels.py [--into docs/identification.md]

``--into`` replaces the table between the ``<!-- bench/multimodels.py -->`` markers of that file.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SPECS = ROOT / "specs"
BEGIN, END = "<!-- bench/multimodels.py: begin -->", "<!-- bench/multimodels.py: end -->"
HOLD, SETTLED, STEP_AT, STEP_AFTER = 35.0, 300, 300, 50  # K, samples, sample, samples


@dataclass(frozen=True)
class OnPlant:
    """A multimodel's closed loop against the nonlinear plant (units of y)."""
    bias: float  # mean f-hat over the settled fault-free hold (gated)
    rms: float  # tracking RMS there
    step_error: float  # max |f-hat - 3| from STEP_AFTER samples after the +3 sensor step (always on)


def on_plant(spec, d) -> OnPlant:
    """Issue 14's acceptance run of design ``d`` against ``spec``'s plant section: the hold with 0.05
    noise and no fault, then the +3 sensor step without noise."""
    from mmdesign.plant import NonlinearPlant
    from mmdesign.reference import simulate

    plant = NonlinearPlant(spec.plant, spec.sampling_time)
    base = spec.scenarios[0]
    end = 2 * SETTLED
    hold = dataclasses.replace(base, steps=end, reference=((0, HOLD),), fault=None, noise_std=0.05, seed=5)
    tr = simulate(d, hold, "gated", plant=plant)
    window = slice(SETTLED, end)
    step = dataclasses.replace(hold, fault=dataclasses.replace(base.fault, start=STEP_AT, magnitude=3.0),
                               noise_std=0.0)
    st = simulate(d, step, "always", plant=plant)
    return OnPlant(float(np.mean(tr.f_hat[window])), float(np.sqrt(np.mean((tr.y_true[window] - HOLD) ** 2))),
                   float(np.max(np.abs(st.f_hat[STEP_AT + STEP_AFTER:end] - 3.0))))


def validation_nrmse(spec) -> float:
    """NRMSE of ``spec``'s multimodel (with its operating points) on the record's validation part."""
    from mmdesign.identify.fit import nrmse
    from mmdesign.identify.record import read_record
    from mmdesign.model import simulate_multimodel

    rec = read_record(SPECS / "data" / "reactor_excite.csv", spec.sampling_time)
    ms = spec.partial_models
    y_hat = simulate_multimodel([(m.A, m.B, m.C) for m in ms], spec.activation.centers, spec.activation.sigma,
                                rec.u, [(m.a, m.c0) for m in ms])
    frac = spec.identification.validation_fraction if spec.identification else 0.3
    v = slice(int(round((1 - frac) * rec.steps)), rec.steps)
    return nrmse(rec.y[v], y_hat[v])


def identification_variant(source: str, orders: str, offsets: bool, name: str) -> str:
    """The source spec's text with other identification settings, identified (``--excite``)."""
    from mmdesign.identify.command import identify_spec
    from mmdesign.spec import parse_spec

    lines = []
    for line in source.splitlines(keepends=True):
        if line.startswith("  orders:") or line.startswith("  offsets:"):
            continue
        lines.append(line)
        if line.startswith("identification:"):
            lines.append(f"  orders: {orders}\n  offsets: {str(offsets).lower()}\n")
    text = "".join(lines)
    new, _, _ = identify_spec(parse_spec(text, "reactor_plant.yaml"), text, excite_plant=True, name=name)
    return new


def multimodels() -> list[tuple[str, str]]:
    """(label, spec text) of each multimodel of the table, the shipped ones first."""
    from mmdesign.linearize import linearize_spec
    from mmdesign.spec import load_spec

    src_path = SPECS / "reactor_plant.yaml"
    src = src_path.read_text()
    jac, _ = linearize_spec(load_spec(src_path), src, max_offset=10.0, name="jacobian")
    return [
        ("linearised, operating points (`reactor_linearized`)", (SPECS / "reactor_linearized.yaml").read_text()),
        ("identified, `offsets: true`, orders [2, 2, 2] (`reactor_identified`)",
         (SPECS / "reactor_identified.yaml").read_text()),
        ("identified, `offsets: true`, orders [2, 2, 1]", identification_variant(src, "[2, 2, 1]", True, "aff221")),
        ("identified offset-free, orders [2, 2, 1] (shipped before)",
         identification_variant(src, "[2, 2, 1]", False, "free221")),
        ("linearised, offsets dropped (`--max-offset 10`)", jac),
    ]


def run() -> list[tuple[str, float, OnPlant]]:
    from mmdesign.pipeline import design
    from mmdesign.spec import parse_spec

    rows = []
    for label, text in multimodels():
        spec = parse_spec(text, "<multimodel>")
        rows.append((label, validation_nrmse(spec), on_plant(spec, design(spec))))
        print(f"bench: {label}: done", file=sys.stderr)
    return rows


def render(rows: list[tuple[str, float, OnPlant]]) -> str:
    out = [BEGIN,
           "| multimodel | validation NRMSE | f-hat bias at the hold | tracking RMS | "
           f"\\|f-hat - 3 K\\| from {STEP_AFTER} samples after a +3 K step |",
           "|---|---|---|---|---|"]
    for label, nr, p in rows:
        out.append(f"| {label} | {nr:.3f} | {p.bias:+.2f} K | {p.rms:.3f} K | {p.step_error:.2f} K |")
    out.append(END)
    return "\n".join(out)


def replace_table(doc: str, table: str) -> str:
    """``doc`` with the text between the markers replaced by ``table`` (which carries them)."""
    i, j = doc.find(BEGIN), doc.find(END)
    if i < 0 or j < i:
        raise SystemExit(f"bench/multimodels.py: the markers {BEGIN} ... {END} are missing")
    return doc[:i] + table + doc[j + len(END):]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--into", type=Path, help="replace the table between the markers of this Markdown file")
    args = ap.parse_args(argv)
    table = render(run())
    if args.into:
        args.into.write_text(replace_table(args.into.read_text(), table))
        print(f"bench: wrote the multimodel table of {args.into}")
    else:
        print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
