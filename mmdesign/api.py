"""The public Python API (docs/api.md): a thin shell over the pipeline stages.

Each function calls the stage that the command line calls, so the API and the CLI cannot
disagree: :func:`load_spec` (spec), :func:`design` (design), :func:`load_design`
(design.json), :func:`simulate` (reference, or the compiled C), :func:`generate` (the
pipeline of ``mmdesign generate``) and :func:`verify` (verify). The classes returned add
what a notebook needs on top of the stages' own types, which they subclass: a
:class:`Trajectory` is a :class:`mmdesign.reference.Trajectory` with ``to_dataframe()`` and
``plot()``, a :class:`Design` a :class:`mmdesign.design.Design` with ``summary()`` and
``controller(i)``, a :class:`Spec` a :class:`mmdesign.spec.Spec` with ``partial_model(i)``.
"""
from __future__ import annotations

import dataclasses
import html
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from .build import compiled_controller
from .control_io import closed_loop_matrices, partial_models_of, state_space
from .design import Design as StageDesign
from .design.lq import LqGain
from .design.artifact import design_json
from .design.artifact import load_design as load_design_file
from .design.artifact import summary as summary_text
from .errors import DesignError, VerifyError
from .outputs import atomic_file
from .pipeline import design as design_stage
from .pipeline import generate as generate_stage
from .plant import MimoNonlinearPlant, NonlinearPlant
from .plots import run_figure
from .reference import Plant, modes, simulate as simulate_stage, simulate_with
from .reference import Trajectory as StageTrajectory
from .plots_mimo import mimo_run_figure
from .reference_mimo import MimoTrajectory as StageMimoTrajectory
from .reference_mimo import simulate_mimo
from .spec import Scenario
from .spec import Spec as StageSpec
from .spec import parse_spec
from .spec import load_spec as load_spec_stage
from .verify import VerifyReport, verify_design
from .verify_mimo import simulate_mimo_c, verify_mimo

__all__ = ["Spec", "PartialModel", "Design", "Controller", "Summary", "Trajectory", "MimoTrajectory",
           "GeneratedController",
           "VerifyReport", "load_spec", "from_control", "design", "load_design", "simulate", "generate", "verify"]


def _fields(obj: Any) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


# --------------------------------------------------------------------------- spec


@dataclass(frozen=True)
class PartialModel:
    """Partial model i, x(k+1) = A x(k) + B u(k), y_i(k) = C x(k), sampled at T (eq. (1))."""

    index: int
    A: np.ndarray
    B: np.ndarray  # column, shape (n_i,); n_i x m for a MIMO spec
    C: np.ndarray  # row, shape (n_i,); p x n_i for a MIMO spec
    T: float

    @property
    def n(self) -> int:
        return int(self.A.shape[0])

    def to_control(self):
        """The partial model as a discrete ``control.StateSpace(A, B, C, 0, dt=T)``, input u, output y;
        a MIMO spec's inputs u_0 .. u_{m-1} and outputs y_0 .. y_{p-1} (needs the ``mmdesign[control]`` extra)."""
        return state_space(self.A, self.B, self.C, self.T, _channels("u", self.B, 1), _channels("y", self.C, 0),
                           [f"x{self.index}_{j}" for j in range(self.n)], f"partial_model_{self.index}")


def _channels(name: str, M: np.ndarray, axis: int, only: Sequence[int] | None = None) -> list[str]:
    """Signal names: ``name`` for a vector (one channel), else ``name_j`` along ``axis`` of ``M``."""
    if np.ndim(M) == 1:
        return [name]
    return [f"{name}_{j}" for j in (range(np.shape(M)[axis]) if only is None else only)]


@dataclass(frozen=True)
class Spec(StageSpec):
    """A validated spec (:class:`mmdesign.spec.Spec`) and the YAML text it was read from."""

    text: str = field(default="", repr=False, compare=False)

    def partial_model(self, i: int) -> PartialModel:
        """Partial model ``i`` (0-based) with the spec's sampling time."""
        m = self.partial_models[_index(i, self.Nm, "partial model")]
        return PartialModel(int(i), m.A, m.B, m.C, self.sampling_time)

    def save(self, path: str | Path) -> Path:
        """Write the spec's YAML text to ``path`` (its SHA-256 is then :attr:`sha256`)."""
        path = Path(path)
        with atomic_file(path) as tmp:
            tmp.write_text(self.text, encoding="utf-8")
        return path


def _index(i: int, count: int, what: str) -> int:
    if not isinstance(i, (int, np.integer)) or isinstance(i, bool) or not 0 <= int(i) < count:
        raise IndexError(f"{what} index {i!r} out of range: the spec has {count}, expected 0 to {count - 1}")
    return int(i)


def _plain(x: Any) -> Any:
    """Numpy arrays and scalars inside a mapping as the lists and numbers YAML writes."""
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


def load_spec(source: str | Path | Mapping[str, Any]) -> Spec:
    """Read and validate a spec: a YAML file's path, or a mapping with the same keys.

    Raises :class:`mmdesign.SpecError` (``file``, ``line``, ``column``, ``field`` of the first
    problem; ``problems`` lists them all). For a mapping, ``file`` is ``<dict>`` and the
    positions are those of its YAML text (:attr:`Spec.text`); the field path names the key.
    """
    if isinstance(source, Mapping):
        text = yaml.safe_dump(_plain(source), sort_keys=False, default_flow_style=None, width=100)
        return Spec(**_fields(parse_spec(text, "<dict>")), text=text)
    s = load_spec_stage(source)
    return Spec(**_fields(s), text=Path(source).read_text(encoding="utf-8"))


def from_control(systems: Sequence[Any], centers: Sequence[Any], sigma: float | Sequence[float], *, u_min: Any,
                 u_max: Any, name: str = "from_control", u_initial: Any = None, F: Any = 1.0, Q: Any = 1.0,
                 R: Any = 1.0, decay_rate: float | str = "max", supervisor: Mapping[str, Any] | None = None,
                 scenarios: Sequence[Mapping[str, Any]] = (), tracked: Sequence[int] | None = None,
                 **sections: Any) -> Spec:
    """A spec whose partial models are the discrete ``control.StateSpace`` ``systems``.

    Parameters
    ----------
    systems : the partial models (A_i, B_i, C_i) of eq. (1), each with D = 0 and the same dt,
        which becomes the spec's ``sampling_time``.
    centers, sigma : the activations (3) in the decision variable u(k-1), one center per system.
    u_min, u_max : the actuator limits (``controller``); ``u_initial`` defaults to ``u_min``.
    name, F, Q, R, decay_rate, supervisor, scenarios : the spec keys of the same names (docs/spec.md);
        ``supervisor`` defaults to ``{}``: the spec's default switching rule (docs/spec.md).
    **sections : any other top-level spec key (``compensation``, ``detector``, ``units``, ...).

    MIMO systems (m inputs, p outputs, issue 19; every system the same m and p): ``centers`` one m-vector
    each, ``sigma`` a number or m numbers, ``u_min``/``u_max``/``u_initial`` a number or m numbers,
    ``tracked`` the outputs with an integrator (``controller.tracked``, default every output), ``F`` the p x q
    fault matrix (the default 1.0 means one additive fault per sensor, F = I_p), ``Q``/``R`` as docs/spec.md.

    Raises ``TypeError`` or ``ValueError`` naming the system that is not a discrete
    StateSpace without feedthrough, or whose dt, inputs or outputs differ from the first one's, and
    :class:`mmdesign.SpecError` for the rest of the spec, as for a file (``file`` is ``<dict>``).
    """
    models, dt = partial_models_of(systems)
    m, p = int(systems[0].ninputs), int(systems[0].noutputs)
    if p > 1 and np.ndim(F) == 0 and float(F) == 1.0:
        F = np.eye(p)
    controller: dict[str, Any] = {"Q": Q, "R": R, "u_min": _plain(u_min), "u_max": _plain(u_max),
                                  "u_initial": _plain(u_min if u_initial is None else u_initial)}
    if tracked is not None:
        controller = {"tracked": [int(j) for j in tracked], **controller}
    doc: dict[str, Any] = {
        "name": name,
        "sampling_time": dt,
        "partial_models": models,
        "activation": {"variable": "u",
                       "centers": _plain(np.ravel(centers) if m == 1 else np.asarray(centers, dtype=float)),
                       "sigma": _plain(sigma)},
        "fault": {"F": _plain(F)},
        "observer": {"decay_rate": decay_rate},
        "controller": controller,
        "supervisor": dict(supervisor) if supervisor is not None else {},
    }
    if scenarios:
        doc["scenarios"] = [dict(s) for s in scenarios]
    doc.update(sections)
    return load_spec(doc)


def _as_spec(spec: StageSpec | str | Path | Mapping[str, Any]) -> StageSpec:
    return spec if isinstance(spec, StageSpec) else load_spec(spec)


# --------------------------------------------------------------------------- design


class Summary(str):
    """The text ``mmdesign design`` prints; a notebook shows it as a table (``_repr_html_``)."""

    rows: tuple[tuple[str, str], ...] = ()

    def _repr_html_(self) -> str:
        lines = str(self).splitlines()
        body = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th><td style='text-align:left'>"
                       f"{html.escape(v)}</td></tr>" for k, v in self.rows)
        return f"<b>{html.escape(lines[0])}</b><table>{body}</table>"


@dataclass(frozen=True)
class Controller:
    """Controller i of the bank: u = -K [x_i; e], K = [k_x, k_e] (``gain``), on the augmented pair
    (A_ai, B_ai) of eq. (5); ``poles`` = eig(A_ai - B_ai K), as in design.json."""

    index: int
    A: np.ndarray  # A_ai
    B: np.ndarray  # B_ai
    C: np.ndarray  # C_i, the output row of the partial model (p x n_i for a MIMO spec)
    gain: LqGain
    T: float
    tracked: tuple[int, ...] = (0,)  # the outputs with an integrator (a MIMO spec's controller.tracked)

    @property
    def K(self) -> np.ndarray:
        return self.gain.K

    @property
    def poles(self) -> np.ndarray:
        return self.gain.poles

    def closed_loop(self):
        """The closed loop of partial model i under its own law, as a discrete ``control.StateSpace``:
        state [x_i(k); e(k)], input y_c(k+1), output y_i(k) (:func:`mmdesign.control_io.closed_loop_matrices`).
        Its poles are :attr:`poles`; its DC gain is 1 (integral action). A MIMO controller: inputs
        y_ref_j of the tracked outputs j, outputs y_0 .. y_{p-1}, states x and e_j; the DC gain from y_ref_j
        to y_j is 1 for every tracked j, 0 to the other tracked outputs."""
        A, B, C = closed_loop_matrices(self.A, self.B, self.C, self.K, self.T)
        n = self.C.shape[-1]
        e = ["e"] if self.C.ndim == 1 else [f"e_{j}" for j in self.tracked]
        return state_space(A, B, C, self.T, _channels("y_ref", self.C, 0, self.tracked), _channels("y", self.C, 0),
                           [f"x{self.index}_{j}" for j in range(n)] + e, f"closed_loop_{self.index}")


@dataclass(frozen=True)
class Design(StageDesign):
    """A certified design (:class:`mmdesign.design.Design`) with notebook views."""

    def summary(self) -> Summary:
        """What ``mmdesign design`` prints, as text; shown as a table in a notebook."""
        text = Summary(summary_text(self))
        c = self.certificate
        rows = [("decay rate alpha", f"{self.observer.alpha:.6g}"
                 + (" (largest certified)" if self.alpha_requested is None else "")),
                ("synthesis", f"{self.observer.synthesis} ({self.observer.solver})"),
                ("certificate", f"LMI min eig {c.lmi_min_eig:.3g}; max rho(N_ij) {c.max_spectral_radius:.6g} "
                                f"< {c.rate_bound:.6g}; cond(X) {c.X_cond:.3g}"),
                ("compensation", self.spec.compensation)]
        rows += [(f"controller {i}", line.split(": ", 1)[1]) for i, line in
                 enumerate(x for x in text.splitlines() if x.startswith("controller "))]
        text.rows = tuple(rows)
        return text

    def controller(self, i: int) -> Controller:
        """Controller ``i`` (0-based) of the bank."""
        i = _index(i, self.mm.Nm, "controller")
        return Controller(i, self.mm.Aa[i], self.mm.Ba[i], self.spec.partial_models[i].C, self.bank[i], self.mm.T,
                          tuple(self.spec.tracked))

    def save(self, path: str | Path) -> Path:
        """Write ``design.json`` (what ``mmdesign design`` writes) to ``path``."""
        path = Path(path)
        with atomic_file(path) as tmp:
            tmp.write_text(design_json(self), encoding="utf-8")
        return path


def _wrap_design(d: StageDesign) -> Design:
    return d if isinstance(d, Design) else Design(**_fields(d))


def design(spec: StageSpec | str | Path | Mapping[str, Any]) -> Design:
    """Design and certify (what ``mmdesign design`` does). Raises :class:`mmdesign.DesignError`
    (exit status 3) saying what to change when the design is infeasible or not certified."""
    return _wrap_design(design_stage(_as_spec(spec)))


def load_design(path: str | Path, spec: StageSpec | str | Path | Mapping[str, Any]) -> Design:
    """Read a ``design.json`` (or a folder holding one) written for ``spec``, without solving the
    LMIs again: what ``--design`` reuses (:func:`mmdesign.design.artifact.load_design`).

    Refused with a :class:`mmdesign.UsageError` (exit status 2) when ``spec`` is not the spec the
    design was made from (its SHA-256 differs) or the file is not a design.json; the LQ bank must
    equal this version's and the observer gains are certified again in numpy.
    """
    return _wrap_design(load_design_file(Path(path), _as_spec(spec)))


# --------------------------------------------------------------------------- simulate


def _dataframe(cols: dict[str, np.ndarray], design: StageDesign | None):
    """The CSV columns of a run as a ``pandas.DataFrame`` indexed by k, with t = k T when the design is known."""
    import pandas as pd

    cols = dict(cols)
    k = cols.pop("k")
    frame = pd.DataFrame(cols, index=pd.Index(k, name="k"))
    if design is not None:
        frame.insert(0, "t", k * design.mm.T)
    return frame


@dataclass
class Trajectory(StageTrajectory):
    """A closed-loop run (:class:`mmdesign.reference.Trajectory`) with a table and a figure."""

    design: StageDesign | None = field(default=None, repr=False, compare=False)

    def to_dataframe(self):
        """The run as a ``pandas.DataFrame`` indexed by the sample k, with the time t = k T and the
        CSV columns of ``mmdesign simulate`` (pandas is the ``mmdesign[test]`` extra or your own)."""
        return _dataframe(self.columns(), self.design)

    def plot(self, nominal: StageTrajectory | None = None):
        """The figure of ``mmdesign simulate --plot`` as a ``matplotlib.figure.Figure``, its axes
        labelled with the spec's ``units:``; no file is written. ``nominal``: a run without
        compensation to draw beside this one."""
        d = self.design
        title = f"{d.spec.name}: {self.meta.get('scenario', '')}" if d is not None else self.meta.get("scenario", "")
        n = d.mm.n if d is not None else self.xhat.shape[1] - 1
        plant = self.meta.get("plant_states")
        labels = (_mode_label(self), _mode_label(nominal) if nominal is not None else "")
        return run_figure(self, nominal, title, n, plant_states=plant, labels=labels,
                          spec=d.spec if d is not None else None)


@dataclass
class MimoTrajectory(StageMimoTrajectory):
    """A MIMO closed-loop run (:class:`mmdesign.reference_mimo.MimoTrajectory`, issue 19) with a table and a
    figure, as :class:`Trajectory`."""

    design: StageDesign | None = field(default=None, repr=False, compare=False)

    def to_dataframe(self):
        """The run as a ``pandas.DataFrame`` indexed by k, with t = k T and the CSV columns of
        ``mmdesign simulate`` (``y_ref_j``, ``y_meas_j``, ``y_true_j``, ``u_j``, ``f_j``, ``f_hat_j``, ...)."""
        return _dataframe(self.columns(), self.design)

    def plot(self, nominal: StageMimoTrajectory | None = None):
        """The figure of ``mmdesign simulate --plot`` for a MIMO spec (:func:`mmdesign.plots_mimo.mimo_run_figure`),
        one panel per output; ``nominal``: a run in another compensation mode to draw beside this one."""
        d = self.design
        if d is None:
            raise ValueError("plot(): this trajectory has no design (run it with mmdesign.simulate)")
        labels = (_mode_label(self), _mode_label(nominal) if nominal is not None else "")
        return mimo_run_figure(self, nominal, f"{d.spec.name}: {self.meta.get('scenario', '')}", d.spec, labels)


def _mode_label(run: StageTrajectory | StageMimoTrajectory) -> str:
    """``compensation <mode>`` of a run, as the CLI's plots name it."""
    mode = run.meta.get("ftc", True)
    return f"compensation {mode if isinstance(mode, str) else ('always' if mode else 'off')}"


def _scenario(d: StageDesign, scenario: str | Scenario | None) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario
    names = [s.name for s in d.spec.scenarios]
    if scenario is None and names:
        return d.spec.scenarios[0]
    if scenario in names:
        return d.spec.scenario(scenario)
    raise ValueError(f"scenario {scenario!r}: not in spec '{d.spec.name}', expected one of {', '.join(names) or '(none)'}"
                     " or a Scenario")


def _plant(d: StageDesign, plant: Plant | StageSpec | str | Path | None) -> Plant | None:
    """``plant``: None (the multimodel), a Plant, or a spec (or its path) whose ``plant:`` section is
    integrated over the design's sampling time (as ``--plant``)."""
    if plant is None or not isinstance(plant, (StageSpec, str, Path)):
        return plant
    pspec = _as_spec(plant)
    if pspec.plant is None:
        raise ValueError(f"plant: {pspec.source} has no plant: section")
    if pspec.sampling_time != d.spec.sampling_time:
        raise ValueError(f"plant: {pspec.source} has sampling_time {pspec.sampling_time:g} s where the design has "
                         f"{d.spec.sampling_time:g} s; the plant is integrated over the controller's T")
    if (len(pspec.plant.inputs), len(pspec.plant.outputs)) != (d.spec.inputs, d.spec.outputs):
        raise ValueError(f"plant: {pspec.source} has {len(pspec.plant.inputs)} input(s) and "
                         f"{len(pspec.plant.outputs)} output(s) where the design has m = {d.spec.inputs} and "
                         f"p = {d.spec.outputs}")
    return NonlinearPlant(pspec.plant, d.spec.sampling_time)


def simulate(design: StageDesign, scenario: str | Scenario | None = None, compensation: str | bool | None = None,
             plant: Plant | StageSpec | str | Path | None = None, backend: str = "python") -> Trajectory:
    """Run a scenario in closed loop (what ``mmdesign simulate`` does).

    ``scenario``: a name of the spec's scenarios or a :class:`mmdesign.spec.Scenario` (default the
    first); ``compensation``: 'always', 'off' or 'gated' (default the spec's); ``plant``: None for
    the design's multimodel, or a spec with a ``plant:`` section; ``backend``: 'python' (the
    reference) or 'c' (the generated C, compiled here).
    """
    if backend not in ("python", "c"):
        raise ValueError(f"backend {backend!r}: expected 'python' or 'c'")
    if not design.spec.is_siso:  # issue 19: the Python reference or the MIMO C, on the multimodel or a MIMO plant
        p = _plant(design, plant)
        mode = design.spec.compensation if compensation is None else compensation
        run_mimo = simulate_mimo if backend == "python" else simulate_mimo_c
        sc = _scenario(design, scenario)
        out = run_mimo(design, sc, ftc=mode,  # type: ignore[arg-type]
                       plant=MimoNonlinearPlant(p) if isinstance(p, NonlinearPlant) else p)
        out.meta.setdefault("scenario", sc.name)
        out.meta.setdefault("ftc", mode)
        return MimoTrajectory(**_fields(out), design=design)  # type: ignore[return-value]
    mode = design.spec.compensation if compensation is None else compensation
    allowed = modes(design)
    if not isinstance(mode, bool) and mode not in allowed:
        raise ValueError(f"compensation {mode!r}: expected one of {', '.join(allowed)}"
                         + ("" if "gated" in allowed else " ('gated' needs compensation: gated in the spec)"))
    sc, p = _scenario(design, scenario), _plant(design, plant)
    if backend == "python":
        run = simulate_stage(design, sc, ftc=mode, plant=p)
    else:
        run = simulate_with(compiled_controller(design), design, sc, ftc=mode, plant=p)
    if isinstance(p, NonlinearPlant):
        run.meta["plant_states"] = p.state_names
    return Trajectory(**_fields(run), design=design)


# --------------------------------------------------------------------------- generate, verify


@dataclass(frozen=True)
class GeneratedController:
    """The folder ``generate`` wrote: ``<name>.h``, ``<name>.c``, ``design.json``, ``README.md``."""

    name: str
    folder: Path
    precision: str
    report: str  # what ``mmdesign generate`` prints

    @property
    def header(self) -> Path:
        return self.folder / f"{self.name}.h"

    @property
    def source(self) -> Path:
        return self.folder / f"{self.name}.c"

    @property
    def files(self) -> tuple[Path, ...]:
        return tuple(sorted(p for p in self.folder.iterdir() if p.is_file()))


def generate(spec: StageSpec | str | Path | Mapping[str, Any], out_dir: str | Path,
             precision: str = "double") -> GeneratedController:
    """Design, render, compile and verify the C into ``out_dir`` (``mmdesign generate --out``).

    ``precision`` ('double' or 'float') is the C type of the build, whatever the spec's
    ``precision`` key says. Raises :class:`mmdesign.VerifyError` (exit status 4) when the C does
    not match the reference; ``out_dir`` is then left as it was.
    """
    if precision not in ("double", "float"):
        raise ValueError(f"precision {precision!r}: expected 'double' or 'float'")
    s = dataclasses.replace(_as_spec(spec), precision=precision)
    report = generate_stage(s, Path(out_dir))
    return GeneratedController(s.name, Path(out_dir), precision, report)


def verify(spec: StageSpec | StageDesign | str | Path | Mapping[str, Any], precision: str | None = None,
           plant: Plant | StageSpec | str | Path | None = None) -> VerifyReport:
    """The C against the Python reference on every scenario and mode (``mmdesign verify``).

    ``spec`` may also be a design, which is then not redone. Returns the report when every run
    passes; raises :class:`mmdesign.VerifyError` (exit status 4), whose ``report`` is the same
    report, when one does not.
    """
    if precision not in (None, "double", "float"):
        raise ValueError(f"precision {precision!r}: expected 'double' or 'float'")
    d = spec if isinstance(spec, StageDesign) else design(spec)
    if not d.spec.is_siso:  # issue 19: the MIMO C against the MIMO reference, on the multimodel or a MIMO plant
        p = _plant(d, plant)
        report = verify_mimo(d, plant=MimoNonlinearPlant(p) if isinstance(p, NonlinearPlant) else p,  # type: ignore[arg-type]
                             precision=precision)
    else:
        report = verify_design(d, plant=_plant(d, plant), precision=precision)
    if not report.ok:
        raise VerifyError(report.text(), report)
    return report
