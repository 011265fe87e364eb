"""The specification of a sweep (``slosh sweep SPEC.toml``): a job, its base and its axes.

A spec is a TOML file::

    job = "simulate"              # simulate, predict or plan
    task = "thesis-sim"           # a scenario name or a task file (simulate, plan)
    paths = ["a.csv", "b.csv"]    # container paths (predict); relative to the spec's folder
    [base]                        # fixed options of every run (optional)
    solver = "piqp"
    [axes]                        # the product of these is swept
    alpha_lim_deg = [15, 10, 7, 5]
    fill = [0.03, 0.04, 0.05]
    wn_scale = [0.9, 1.0, 1.1]
    controller = ["reactive", "shaped"]

Each point of the product is one run, named by its index in the product (``run``, in the order
of the axes as written, the last varying fastest) and identified by a digest of the job, the base
and the point (``run_id``), which is how ``--resume`` knows a finished row. The options of each
job and their ranges are in :data:`OPTIONS`; a bad spec is refused before anything runs, with
the option and the value named.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from slosh_toolkit.errors import InputError
from slosh_toolkit.files.logs import finite_number, short_repr

__all__ = ["JOBS", "OPTIONS", "MAX_RUNS", "SweepSpec", "load_spec", "parse_spec", "spec_inputs"]

JOBS = ("simulate", "predict", "plan")
#: Largest number of runs of one sweep.
MAX_RUNS = 1_000_000
#: The options a spec may set (in ``[base]`` or as an axis), per job: (kind, lower, upper, unit).
#: ``kind``: ``float``, ``int``, ``str`` (upper is then the tuple of choices) or ``bool``.
_COMMON = {"seed": ("int", 0, 2**31 - 1, "-")}
_SIM = {
    "alpha_lim_deg": ("float", 0.5, 60.0, "deg"),
    "fill": ("float", 1e-3, 1.0, "m"),
    "wn_scale": ("float", 0.2, 5.0, "-"),
    "xi_scale": ("float", 0.0, 20.0, "-"),
    "controller": ("str", None, ("reactive", "shaped", "mpc"), ""),
    "solver": ("str", None, ("piqp", "casadi", "c"), ""),
    "engine": ("str", None, ("auto", "python", "c"), ""),
    "initial_alpha_deg": ("float", 0.0, 45.0, "deg"),
    "t_max": ("float", 0.1, 120.0, "s"),
    "freeboard": ("float", 0.0, 1.0, "m"),
    "events": ("str", None, None, ""),
}
OPTIONS = {
    "simulate": {**_COMMON, **_SIM},
    "plan": {**_COMMON, "alpha_lim_deg": _SIM["alpha_lim_deg"], "fill": _SIM["fill"], "wn_scale": _SIM["wn_scale"],
             "robust": ("float", 0.0, 0.5, "-"), "freeboard": _SIM["freeboard"]},
    "predict": {**_COMMON, "path": ("str", None, None, ""), "wn": ("float", 0.1, 1000.0, "rad/s"),
                "xi": ("float", 0.0, 0.99, "-"), "fill": _SIM["fill"], "wn_scale": _SIM["wn_scale"],
                "radius": ("float", 1e-4, 10.0, "m"), "freeboard": _SIM["freeboard"],
                "model": ("str", None, ("pendulum", "modal", "rotating", "nonlinear"), ""),
                "settle": ("float", 0.0, 600.0, "s")},
}


@dataclass(frozen=True)
class SweepSpec:
    """A checked spec: ``job``; ``task`` (scenario name or task file, simulate and plan);
    ``base`` and ``axes`` (name -> value, name -> tuple of values); ``folder`` the spec's folder."""

    job: str
    task: str | None
    base: dict
    axes: dict
    folder: str = "."
    source: dict = field(default_factory=dict, compare=False)

    @property
    def n_runs(self) -> int:
        return math.prod(len(v) for v in self.axes.values()) if self.axes else 1

    def points(self):
        """The runs in order: ``(run, run_id, options)`` with ``options`` = base + the point."""
        names = list(self.axes)
        for k, combo in enumerate(itertools.product(*(self.axes[n] for n in names))):
            opts = {**self.base, **dict(zip(names, combo))}
            yield k, run_id(self.job, self.task, opts), opts

    def input_files(self) -> list[str]:
        """Every file the sweep's runs read: its task file and the files that names, its paths
        (relative ones in the spec's folder); InputError if the task file is bad."""
        from slosh_toolkit.sweeps.jobs import resolve_task

        files: list[str] = []
        if self.task is not None:
            _, path, task = resolve_task(self.task, self.folder)
            if path is not None:
                files += [str(path), *task.input_files()]
        paths = [*self.axes.get("path", ()), *([self.base["path"]] if "path" in self.base else [])]
        paths += [*self.axes.get("events", ()), *([self.base["events"]] if "events" in self.base else [])]
        files += [str(p if Path(p).is_absolute() else Path(self.folder) / p) for p in paths]
        return files

    def digest(self) -> str:
        """The spec's identity (job, task, base, axes): a resumed sweep must have the same."""
        return _digest({"job": self.job, "task": self.task, "base": self.base,
                        "axes": {k: list(v) for k, v in self.axes.items()}})


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def run_id(job: str, task, opts: dict) -> str:
    """The digest of one run's inputs (what ``--resume`` matches)."""
    return _digest({"job": job, "task": task, "options": opts})


def _check_value(job: str, name: str, v, where: str):
    spec = OPTIONS[job].get(name)
    if spec is None:
        raise InputError(f"{where}: {job!r} has no option {short_repr(name)} (options: {', '.join(sorted(OPTIONS[job]))})")
    kind, lo, hi, unit = spec
    if kind == "str":
        if not isinstance(v, str) or not v or len(v) > 4096:
            raise InputError(f"{where}: {name} must be a non-empty string, got {short_repr(v)}")
        if hi is not None and v not in hi:
            raise InputError(f"{where}: {name} must be one of {', '.join(hi)}, got {short_repr(v)}")
        return v
    f = finite_number(v)
    if f is None and (isinstance(v, bool) or not isinstance(v, (int, float))):
        raise InputError(f"{where}: {name} must be a number [{unit}], got {short_repr(v)}")
    if f is not None and kind == "int" and not f.is_integer():
        raise InputError(f"{where}: {name} must be an integer, got {short_repr(v)}")
    if f is None or not lo <= f <= hi:
        raise InputError(f"{where}: {name} must be in [{lo:g}, {hi:g}] {unit}, got {short_repr(v)}")
    return int(v) if kind == "int" else f


def parse_spec(doc: dict, folder: str | Path = ".", where: str = "sweep spec") -> SweepSpec:
    """Check a parsed TOML document (module docstring) and return the spec."""
    if not isinstance(doc, dict):
        raise InputError(f"{where} must be a TOML table")
    unknown = set(doc) - {"job", "task", "paths", "base", "axes"}
    if unknown:
        raise InputError(f"{where}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(sorted(unknown))} "
                         "(keys: job, task, paths, base, axes)")
    job = doc.get("job")
    if job not in JOBS:
        raise InputError(f"{where}: job must be one of {', '.join(JOBS)}, got {short_repr(job)}")
    task = doc.get("task")
    if job in ("simulate", "plan"):
        if not isinstance(task, str) or not task:
            raise InputError(f"{where}: job {job!r} needs task = \"SCENARIO\" or a task file")
    elif task is not None:
        raise InputError(f"{where}: job 'predict' takes paths, not a task")
    base = doc.get("base", {})
    axes_doc = doc.get("axes", {})
    if not isinstance(base, dict) or not isinstance(axes_doc, dict):
        raise InputError(f"{where}: [base] and [axes] must be tables")
    base = {k: _check_value(job, k, v, f"{where} [base]") for k, v in base.items()}
    axes = {}
    for k, vals in axes_doc.items():
        if not isinstance(vals, list) or not vals:
            raise InputError(f"{where} [axes]: {k} must be a non-empty list, got {short_repr(vals)}")
        if k in base:
            raise InputError(f"{where}: {k} is both in [base] and an axis")
        checked = tuple(_check_value(job, k, v, f"{where} [axes]") for v in vals)
        if len(set(checked)) != len(checked):
            raise InputError(f"{where} [axes]: {k} lists a value twice")
        axes[k] = checked
    if job == "predict":
        paths = doc.get("paths")
        if paths is not None:
            if "path" in axes or "path" in base:
                raise InputError(f"{where}: give the paths either as paths = [...] or as a 'path' axis, not both")
            if not isinstance(paths, list) or not paths:
                raise InputError(f"{where}: paths must be a non-empty list of files")
            axes = {"path": tuple(_check_value(job, "path", p, f"{where} paths") for p in paths), **axes}
        if "path" not in axes and "path" not in base:
            raise InputError(f"{where}: job 'predict' needs paths = [\"a.csv\", ...]")
        if not any(k in axes or k in base for k in ("wn",)):
            raise InputError(f"{where}: job 'predict' needs the liquid's wn (and xi) in [base] or [axes]")
    spec = SweepSpec(job, task, base, axes, str(folder), source=doc)
    if spec.n_runs > MAX_RUNS:
        raise InputError(f"{where}: {spec.n_runs} runs, more than {MAX_RUNS}")
    for ev in (*axes.get("events", ()), *([base["events"]] if "events" in base else [])):
        from slosh_toolkit.control.events import load_events

        load_events(ev if Path(ev).is_absolute() else Path(folder) / ev)  # a bad events file: before any run
    return spec


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a TOML spec (at most 1 MB)."""
    from slosh_toolkit.files.logs import read_toml

    doc = read_toml(path, "sweep spec", 1 << 20)
    return parse_spec(doc, Path(path).resolve().parent, f"sweep spec {str(path)!r}")


def spec_inputs(path: str | Path) -> list[str]:
    """The files the sweep spec ``path`` makes its runs read (:meth:`SweepSpec.input_files`)."""
    return load_spec(path).input_files()
