"""The observer kinds side by side (issue 18): the paper's section 5 comparison and the speed-noise trade-off.

For the paper's numerical example and the reactor, each kind (``uimo``, ``pimo``, and ``filtered`` at
several ``fault_variation`` settings) is designed and run through the Python reference:

* the certified RMS gain from measurement noise to f-hat - f (``filtered``; the UIMO's is 1: f-hat takes
  all the noise), and the measured one: no fault, a long hold, white noise of the spec's scale;
* the settling of f-hat after a sensor step (samples until |f-hat - f| stays within 5% of the step),
  noise-free;
* the f-hat error RMS on a sine, a ramp and a step sensor fault, noise-free (the paper's Fig. 9 claim).
* on the numerical example, two more rows with ``observer.harmonics: [50]`` (pimo, filtered 0.15) and a
  column: the period-50 part of f-hat - f when a period-50 input harmonic is added to the step run.

    .venv/bin/python bench/observers.py [--out docs/observers.md]

writes the tables and ``docs/observers.png`` (f-hat - f and the output per observer on a sine, a ramp and a
step fault of the numerical example: the paper's Fig. 9 in our terms).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

VARIATIONS = (0.05, 0.15, 0.5, 2.0)
CASES = {  # spec: (noise std of the hold, step magnitude, hold reference)
    "numerical": (0.003, 0.1, ((0, 0.15), (1, 0.30))),
    "reactor": (0.05, 3.0, ((0, 0.0), (1, 28.0), (121, 35.0))),
}
SHAPES = (("sine", {"period": 150.0}), ("ramp", {"duration": 200}), ("step", {}))
HARMONIC = {"numerical": 0.07}  # spec: amplitude of a period-50 input harmonic (specs/numerical_harmonic.yaml)
PERIOD = 50.0


def settings(name: str):
    yield "uimo", "uimo", {}
    yield "pimo", "pimo", {}
    for v in VARIATIONS:
        yield f"filtered {v:g}", "filtered", {"fault_variation": v}
    if name in HARMONIC:  # observer.harmonics: docs/method.md, "Harmonic disturbances"
        yield f"pimo, harmonics [{PERIOD:g}]", "pimo", {"harmonics": (PERIOD,)}
        yield f"filtered 0.15, harmonics [{PERIOD:g}]", "filtered", {"fault_variation": 0.15, "harmonics": (PERIOD,)}


def designs(name: str) -> dict:
    from mmdesign.design import synthesize
    from mmdesign.spec import load_spec

    spec = load_spec(ROOT / "specs" / f"{name}.yaml")
    out = {}
    for label, kind, kw in settings(name):
        out[label] = synthesize(dataclasses.replace(spec, observer=dataclasses.replace(spec.observer, kind=kind, **kw)))
    return out


def harmonic_share(x: np.ndarray, period: float) -> float:
    """The amplitude of the component of x at ``period`` (a window of whole periods)."""
    k = np.arange(len(x))
    return float(2 * np.hypot(np.mean(x * np.sin(2 * np.pi * k / period)), np.mean(x * np.cos(2 * np.pi * k / period))))


def settling(f_hat: np.ndarray, f: np.ndarray, start: int, size: float) -> int:
    """Samples after ``start`` until |f-hat - f| <= 5% of ``size`` for good."""
    bad = np.nonzero(np.abs(f_hat[start:] - f[start:]) > 0.05 * abs(size))[0]
    return int(bad[-1] + 1) if len(bad) else 0


def measure(name: str, ds: dict) -> list[dict]:
    from mmdesign.reference import simulate
    from mmdesign.spec import FaultSignal

    noise, mag, hold_ref = CASES[name]
    sc = ds["uimo"].spec.scenarios[0]
    k0 = sc.fault.start
    hold = dataclasses.replace(sc, steps=2400, reference=hold_ref, fault=None, noise_std=noise, seed=1)
    rows = []
    for label, d in ds.items():
        tr = simulate(d, hold, True)
        e = tr.f_hat[400:] - tr.f[400:]
        row = {"observer": label, "alpha": d.observer.alpha, "bound": d.certificate.noise_gain,
               "measured": float(np.sqrt(np.mean(e ** 2))) / noise}
        for shape, params in SHAPES:
            f = dataclasses.replace(sc.fault, shape=shape, magnitude=mag, **params)
            run = simulate(d, dataclasses.replace(sc, fault=f, noise_std=0.0), True)
            row[shape] = float(np.sqrt(np.mean((run.f_hat[k0:] - run.f[k0:]) ** 2)))
            if shape == "step":
                row["settle"] = settling(run.f_hat, run.f, k0, mag)
                row["track"] = float(np.sqrt(np.mean((run.y_true[k0:] - run.y_ref[k0:]) ** 2)))
                if name in HARMONIC:  # the same step with the input harmonic: its share of f-hat - f after it
                    wave = FaultSignal("sine", 0, HARMONIC[name], period=PERIOD)
                    run = simulate(d, dataclasses.replace(sc, fault=f, noise_std=0.0, disturbance=wave), True)
                    row["harmonic"] = harmonic_share((run.f_hat - run.f)[k0 + 50:k0 + 300], PERIOD)
        rows.append(row)
    return rows


def table(name: str, rows: list[dict], unit: str) -> str:
    L = [f"### {name}", "",
         "| observer | alpha | noise to f-hat, certified | measured | f-hat settling after a step (samples, 5%) "
         f"| f-hat error RMS: sine ({unit}) | ramp ({unit}) | step ({unit}) | tracking RMS after the step ({unit}) |"
         + (f" period-{PERIOD:g} input harmonic in f-hat - f ({unit}) |" if name in HARMONIC else ""),
         "|---|---|---|---|---|---|---|---|---|" + ("---|" if name in HARMONIC else "")]
    for r in rows:
        bound = "1 (f-hat takes the noise)" if r["observer"] == "uimo" else (
            "-" if r["bound"] is None else f"{r['bound']:.3g}")
        L.append(f"| {r['observer']} | {r['alpha']:.4g} | {bound} | {r['measured']:.3g} | {r['settle']} | "
                 f"{r['sine']:.3g} | {r['ramp']:.3g} | {r['step']:.3g} | {r['track']:.3g} |"
                 + (f" {r['harmonic']:.2g} |" if name in HARMONIC else ""))
    return "\n".join(L) + "\n"


def figure(ds: dict, path: Path) -> None:
    """f-hat - f and y per observer on a sine, a ramp and a step fault: the paper's Fig. 9 in our terms."""
    from matplotlib.figure import Figure

    from mmdesign.plots import axis_labels
    from mmdesign.reference import simulate

    spec = ds["uimo"].spec
    sc = spec.scenarios[0]
    labels = axis_labels(spec)
    fig = Figure(figsize=(12, 6.5))
    axes = fig.subplots(2, 3, sharex=True)
    for col, (shape, params) in enumerate(SHAPES):
        f = dataclasses.replace(sc.fault, shape=shape, **params)
        run_sc = dataclasses.replace(sc, fault=f, noise_std=0.0)
        first = True
        for label in ("uimo", "pimo", "filtered 0.15"):
            tr = simulate(ds[label], run_sc, True)
            k = np.arange(tr.steps)
            if first:
                axes[1, col].plot(k, tr.y_ref, "k", lw=2.5, alpha=0.3, label="reference y_c")
                first = False
            axes[0, col].plot(k, tr.f_hat - tr.f, lw=1, label=f"{label}")
            axes[1, col].plot(k, tr.y_true, lw=1, label=f"y, {label}")
        axes[0, col].set_title(f"{shape} sensor fault from k = {f.start}")
        axes[1, col].set_xlabel(labels["k"])
    axes[0, 0].set_ylabel("fault-estimate error f-hat - f" + labels["y"][len("output y"):])
    axes[1, 0].set_ylabel(labels["y"])
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    fig.suptitle(f"{spec.name}: fault-estimate error and output per observer kind, noise-free, compensation always")
    fig.tight_layout()
    fig.savefig(path, dpi=80)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "observers.md")
    args = ap.parse_args(argv)
    parts = ["# Observer kinds side by side", "",
             "Written by `bench/observers.py` (`make observers`); do not edit by hand. The method is in "
             "docs/method.md, \"Observer kinds\". *Noise to f-hat*: RMS(f-hat - f) / RMS(noise) with white "
             "measurement noise and no fault, over samples 400..2399 of a hold (numerical: noise 0.003, "
             "reactor: 0.05 K, seed 1); the certified figure is the bound of the `filtered` synthesis (and of the "
             "`pimo` when its LMIs hold it). The fault runs are noise-free, of the first scenario of each spec, "
             "compensation always; *settling*: samples after the step until |f-hat - f| stays within 5% of it. "
             f"*Input harmonic* (numerical): the step run again with a period-{PERIOD:g} sine of amplitude "
             f"{HARMONIC['numerical']:g} added to the plant's input (about 10% of the reference in y, "
             "specs/numerical_harmonic.yaml); the amplitude of its period in f-hat - f over the 250 samples from "
             "50 after the step. The `harmonics` rows carry the oscillator (docs/method.md, \"Harmonic "
             "disturbances\"); their other columns are the oscillator's cost when no harmonic is there.",
             ""]
    ds_num = None
    for name in CASES:
        ds = designs(name)
        unit = ds["uimo"].spec.units.y if ds["uimo"].spec.units.is_given("y") else "units of y"
        parts.append(table(name, measure(name, ds), unit))
        if name == "numerical":
            ds_num = ds
    png = args.out.with_suffix(".png")
    figure(ds_num, png)
    parts += [f"![observers]({png.name})", "", f"Machine: {os.cpu_count()} cores; Python {sys.version.split()[0]}.", ""]
    args.out.write_text("\n".join(parts))
    print(f"wrote {args.out} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
