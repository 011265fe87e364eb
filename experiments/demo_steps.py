"""The main job (``make demo`` = ``slosh demo --out out``): every capability of the toolkit on
built-in defaults, one step each, collected in ``out/report.md`` with its figures.

The demo is a table of experiments (:data:`STEPS`, each an
:class:`slosh_toolkit.experiments.experiment.Experiment`) looped over by :func:`run_demo`; each
adds a section to the report and may use what earlier ones produced (the context):

1. thesis tables 5.2-5.4: sloshing parameters of the mug and glass, the motions' task positions;
2. identification: the shipped synthetic recordings -> ``identified.json`` (used below), and the
   real free decay when the real recordings are given; 3. its accuracy on seeded synthetic logs;
4. ``slosh predict`` on the Table 5.3 straight-line motion with the identified parameters;
5. the spill constraint: the analytic bound against the numeric truth, and the C backend;
6. the closed loop: the thesis's simulations (Figs. 5.12-5.20) with the exact QCQP and PIQP;
7. tight limits: the reactive against the shaped controller;
8. the generated C controller (``slosh codegen``) and the solver benchmark (``slosh bench``);
   9. the time of the whole C step of both controllers;
10. the sloshing angle from depth images (``slosh measure``) on the synthetic renderer;
11. hardware in the loop: ``slosh-hil-target`` against the real-time plant (``slosh hil``),
    nominal and with faults; 12. (full demo only) HIL camera runs under CPU overload;
13. hostile input: how the command line answers outputs over inputs, special files, absurd
    numbers and broken files (``docs/inputs.md``);
14. your robot: the shipped UR5 and Panda task files with the generated C step;
15. offline minimum-time plans (``slosh plan``) against TOPP-RA and the on-line controllers;
    15b. on-line events: a new goal while moving and an emergency stop, per controller;
16. the measured liquid in the loop: model-only, camera and perfect-sensor feedback;
17. a small sweep (``slosh sweep``) serially and on local Dask workers;
18. the HIL loop over ABB's EGM against the native packets;
19.-21. with the real Bologna recordings (``--real-data DIR`` or ``SLOSH_REAL_DATA``): validation,
    every liquid model, and (full demo only) wn and xi from each of their motions.

The quick demo (the default) runs each step once on a small configuration (about 5 minutes on 2
cores); the full demo (``DemoConfig(full=True)``, ``slosh demo --full``) runs every study on its
own configuration (about 20 minutes). A step whose extra (:mod:`slosh_toolkit.extras`) is not
installed is skipped, and its section names the extra.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

from slosh_toolkit.errors import ParameterError
from slosh_toolkit.experiments import (closed_loop_camera, constraint_compare, egm_demo, engine_benchmark, hil_demo,
                                       hil_overload, hostile_demo, identification_accuracy, identification_demo,
                                       identify_forced_real, measurement_accuracy, mpc_realtime, offline_frontier,
                                       online_frontier, predict_demo, robustness_map, solver_benchmark,
                                       step_benchmark, sweep_demo, thesis_simulations, thesis_tables, tight_limits,
                                       tilt_frontier, track_play, validate_models, validate_real, validate_tilt,
                                       your_robot)
from slosh_toolkit.experiments.experiment import Experiment, skipped_text
from slosh_toolkit.experiments.report import Report, Section, save_config

__all__ = ["DemoConfig", "STEPS", "run_demo", "run_steps"]

#: The demo's steps, in the report's order.
STEPS: tuple[Experiment, ...] = (
    thesis_tables.EXPERIMENT, identification_demo.EXPERIMENT, identification_accuracy.EXPERIMENT,
    predict_demo.EXPERIMENT, constraint_compare.EXPERIMENT, thesis_simulations.EXPERIMENT, tight_limits.EXPERIMENT,
    solver_benchmark.EXPERIMENT, step_benchmark.EXPERIMENT, measurement_accuracy.EXPERIMENT, hil_demo.EXPERIMENT,
    hil_overload.EXPERIMENT, hostile_demo.EXPERIMENT, your_robot.EXPERIMENT, offline_frontier.EXPERIMENT,
    tilt_frontier.EXPERIMENT, track_play.EXPERIMENT,
    online_frontier.EXPERIMENT, mpc_realtime.EXPERIMENT,
    closed_loop_camera.EXPERIMENT, sweep_demo.EXPERIMENT, engine_benchmark.EXPERIMENT, robustness_map.EXPERIMENT, egm_demo.EXPERIMENT, validate_real.EXPERIMENT,
    validate_models.EXPERIMENT, validate_tilt.EXPERIMENT, identify_forced_real.EXPERIMENT,
)

METHOD = ("Method: R. Maderna, *Robotic handling of liquids with spilling avoidance: a constraint-based control "
          "approach*, Politecnico di Milano, 2017, with the project's errata.")

REAL_SKIPPED = ("Skipped: the recordings are not part of the repository. Run `slosh demo --real-data DIR` (or set "
                "`SLOSH_REAL_DATA`) with the folder of the Bologna recordings to add this section and the real free "
                "decay of the identification section; docs/results.md lists the figures measured on them.")


@dataclass(frozen=True)
class DemoConfig:
    """The demo's options.

    Attributes
    ----------
    out : str
        The output folder.
    real_data : str or None
        The folder of the real recordings (``None``: ``$SLOSH_REAL_DATA``, else skip what needs them).
    accuracy_runs : int
        Recordings per pair in the identification benchmark (0 skips it; the quick demo runs at
        most 2).
    bench_instances : int
        QCQPs in the solver benchmark (the quick demo at most 500).
    real_forced : bool
        The identification from the real motions (about 5 min; full demo, with ``real_data``).
    full : bool
        The full reproduction (every thesis table and study on its own configuration, about 20
        min on 2 cores) instead of the quick pass (about 5 min).
    """

    out: str = "out"
    real_data: str | None = None
    accuracy_runs: int = 10
    bench_instances: int = 10000
    real_forced: bool = True
    full: bool = False

    def __post_init__(self) -> None:
        if self.accuracy_runs < 0:
            raise ParameterError(f"accuracy_runs must be at least 0, got {self.accuracy_runs}")
        if self.bench_instances < 1:
            raise ParameterError(f"bench_instances must be at least 1, got {self.bench_instances}")


def _intro(cfg: DemoConfig) -> str:
    if cfg.full:
        mode = ("Full reproduction (`slosh demo --full`): every thesis table and study on its own configuration, "
                "and a short HIL overload study (about 20 minutes on 2 cores; `slosh demo` runs a quick pass of "
                "about 5 minutes).")
    else:
        mode = ("Quick demo (`make demo` = `slosh demo --out out`): one short pass through each capability on a small "
                "configuration (about 5 minutes on 2 cores). `slosh demo --full` gives the full reproduction: every "
                "thesis table and study on its own configuration (all limits, cases and runs), and a short HIL "
                "overload study (about 20 minutes).")
    return (f"{mode} Every number below is computed by this run; the configuration of each step is saved beside its "
            f"results (`*.config.json`). {METHOD}")


def run_steps(steps: Sequence[Experiment], report: Report, context: dict) -> dict:
    """Run ``steps`` in turn, each adding its section to ``report``; the summary.

    Parameters
    ----------
    steps : sequence of Experiment
        The steps (the full-only ones are left out unless ``context["full"]``).
    report : Report
        The report the sections are added to.
    context : dict
        ``full``, ``out``, ``real_data`` and ``options`` (the module notes of
        :mod:`slosh_toolkit.experiments.experiment`); every step's result is added under its key.

    Returns
    -------
    dict
        Each step's summary under its key; ``skipped``: the steps skipped (key -> the missing
        extras, or the reason it cannot run here); ``step_seconds``: each run step's wall time [s].
    """
    chosen = [s for s in steps if context["full"] or not s.full_only]
    out = Path(context["out"])
    summary: dict = {"skipped": {}, "step_seconds": {}}
    real_noted = False
    for k, step in enumerate(chosen, 1):
        def log(msg: str, k: int = k) -> None:
            print(f"[demo {k}/{len(chosen)}] {msg}", flush=True)

        context["log"] = log
        key = step.summary_key
        if step.needs_real_data and context.get("real_data") is None:
            if not real_noted:
                log("real-data validation skipped (give --real-data DIR or set SLOSH_REAL_DATA)")
                report.add(Section("Validation on real recordings (Bologna lemniscates)").text(REAL_SKIPPED))
                real_noted = True
            continue
        gone = step.missing_extras()
        why = None if gone or step.unavailable is None else step.unavailable()
        if gone or why:
            text = " ".join(skipped_text(e) for e in gone) if gone else f"Skipped: {why}"
            log(f"{step.title}: {text}")
            report.add(Section(step.heading or step.title).text(text))
            summary["skipped"][key] = gone or why
            continue
        config = step.demo_config(context["full"])
        if step.adapt is not None:
            config = step.adapt(config, context)
            if config is None:
                continue
        log(step.title)
        t0 = time.perf_counter()
        result, section = step.execute(config, out, context)
        context[key] = result
        report.add(section)
        summary[key] = step.summarize(result)
        summary["step_seconds"][key] = time.perf_counter() - t0
        log(f"{step.name}: {summary['step_seconds'][key]:.0f} s")
    return summary


def run_demo(cfg: DemoConfig, steps: Sequence[Experiment] | None = None) -> dict:
    """Run the demo (quick, or full with ``cfg.full``) and write ``report.md`` into ``cfg.out``.

    Parameters
    ----------
    cfg : DemoConfig
        The options.
    steps : sequence of Experiment, optional
        The steps to run (default: :data:`STEPS`).

    Returns
    -------
    dict
        The summary of :func:`run_steps`, with ``elapsed_s``, ``report`` (its path) and
        ``config``.
    """
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    save_config(out, "demo", cfg)
    real = cfg.real_data or os.environ.get("SLOSH_REAL_DATA")
    real = Path(real) if real and Path(real).is_dir() else None
    report = Report("slosh-toolkit demo report", intro=_intro(cfg))
    t0 = time.perf_counter()
    context = {"full": cfg.full, "out": out, "real_data": real, "options": cfg}
    summary = run_steps(STEPS if steps is None else steps, report, context)
    report.write(out / "report.md")
    summary["elapsed_s"] = time.perf_counter() - t0
    summary["report"] = str(out / "report.md")
    summary["config"] = asdict(cfg)
    return summary
