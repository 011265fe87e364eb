"""One run of a sweep (:mod:`slosh_toolkit.sweeps.spec`): a job with its options, as a row.

:func:`run_one` is what a worker executes; it never raises for the run's own failure: the row
then has ``status = "error"`` and the error's text, and the sweep goes on. Every row has the
same columns (:data:`OUTPUTS`, NaN or empty where a job has no such output), so rows of
different jobs and failed rows share one table.

The liquid of a run: the scenario's (or the task's) identified parameters; ``fill`` [m] scales
them by tank theory's ratio at that fill to the container's own (``wn`` and ``xi`` of
:func:`slosh_toolkit.liquid.pendulum.tank_theory`), keeping what identification measured; ``wn_scale`` and
``xi_scale`` make the *plant's* liquid differ from the model's (the controller and the planner
keep the model's), as a model error.
"""

from __future__ import annotations

import math
import time
import traceback
from pathlib import Path

__all__ = ["OUTPUTS", "run_one", "run_chunk", "resolve_task"]

#: The output columns of every row: name -> (type, unit).
OUTPUTS = {
    "status": ("str", ""), "error": ("str", ""),
    "peak_alpha_deg": ("float", "deg"), "peak_wall_height": ("float", "m"), "motion_time": ("float", "s"),
    "stopped": ("bool", ""), "within_limit": ("bool", ""), "spills": ("bool", ""), "final_error": ("float", "m"),
    "event_reached_after": ("float", "s"),
}
#: A run holds its limit when its true peak is at most this above it [deg].
LIMIT_TOLERANCE_DEG = 0.05


def resolve_task(name: str, folder: str):
    """``(scenario, None, None)`` for a scenario name, else ``(None, path, task)`` for a task file
    (relative to the spec's folder) or a shipped task, loaded."""
    from slosh_toolkit.robots.scenarios import SCENARIOS
    from slosh_toolkit.robots.task import load_task, shipped_task

    if name in SCENARIOS:
        return name, None, None
    p = Path(name) if Path(name).is_absolute() else Path(folder) / name
    p = p if p.is_file() else shipped_task(name)
    return None, p, load_task(p)


def _peak_row(peak: float, alpha_lim: float, radius: float | None) -> dict:
    """The outputs of a run's true peak angle ``peak`` [rad] under the limit ``alpha_lim`` [rad]."""
    out = {"peak_alpha_deg": math.degrees(peak),
           "within_limit": bool(math.degrees(peak) <= math.degrees(alpha_lim) + LIMIT_TOLERANCE_DEG)}
    if radius is not None:
        out["peak_wall_height"] = radius * math.tan(min(peak, math.radians(89.0)))
    return out


def _liquid(scenario, task, opts):
    """(model params, plant params or None, container radius [m] or None)."""
    from slosh_toolkit.robots.scenarios import get_container, get_scenario
    from slosh_toolkit.liquid.pendulum import SloshParams, tank_theory

    if scenario is not None:
        cont = get_container(get_scenario(scenario).container)
        params, radius, fill0, liquid = cont.params(), cont.radius, cont.fill, cont.liquid
    else:
        from slosh_toolkit.liquid.pendulum import MILK

        params, c = task.params(), task.container
        radius, fill0 = c.get("radius"), c.get("fill")
        liquid = MILK
        if "name" in c:
            cont = get_container(c["name"])
            radius, fill0, liquid = cont.radius, cont.fill, cont.liquid
    if "fill" in opts:
        if radius is None or fill0 is None:
            raise ValueError("a fill axis needs a container with a radius and a fill (a task's [container] "
                             "radius and fill, or a named container)")
        a, b = tank_theory(radius, opts["fill"], liquid), tank_theory(radius, fill0, liquid)
        params = SloshParams(params.wn * a.wn / b.wn, params.xi * a.xi / b.xi, g=params.g,
                             source=f"{params.source}, fill {opts['fill']:g} m")
    plant = None
    ws, xs = opts.get("wn_scale", 1.0), opts.get("xi_scale", 1.0)
    if ws != 1.0 or xs != 1.0:
        plant = SloshParams(params.wn * ws, params.xi * xs, g=params.g)
    return params, plant, radius


def _simulate(task_name: str, opts: dict, folder: str, sims: dict | None = None) -> dict:
    import numpy as np

    from slosh_toolkit.control.simulator import SimConfig, simulate

    scenario, path, task = resolve_task(task_name, folder)
    engine = opts.get("engine", "auto")
    solver = opts.get("solver", "c" if engine == "c" else "piqp")
    if engine == "c" and solver != "c":
        raise ValueError(f"engine = \"c\" runs the generated C solver (solver = \"c\"), got solver = {solver!r}")
    run = (sims or {}).get("python", simulate)  # with the shaped controller's mode oracle when given
    if solver == "c":  # the generated C solver (python engine) or the C loop (auto: it runs every sweep case)
        key = "c" if engine in ("c", "auto") else "python-c"
        if not sims or key not in sims:
            raise ValueError(f"solver \"c\" (engine {engine!r}) needs the generated C code, which this runner "
                             "was not given (slosh sweep gives it)")
        run = sims[key]
    kw = {"solver": solver, "initial_alpha_deg": opts.get("initial_alpha_deg", 0.0)}
    for k in ("controller", "t_max"):
        if k in opts:
            kw[k] = opts[k]
    if "alpha_lim_deg" in opts:
        kw["alpha_lim"] = math.radians(opts["alpha_lim_deg"])
    if "events" in opts:  # an events file, relative to the spec's folder
        e = Path(opts["events"])
        kw["events"] = str(e if e.is_absolute() else Path(folder) / e)
    cfg = SimConfig(scenario=scenario, **kw) if scenario is not None else SimConfig.for_task(path, **kw)
    params, plant, radius = _liquid(scenario, task, opts)
    res = run(cfg, params=params, plant_params=plant)
    sm = res.summary()
    ev = sm.get("events") or [{}]
    return {**_peak_row(float(np.max(res.alpha)), cfg.alpha_lim, radius), "motion_time": float(res.motion_time()),
            "stopped": bool(sm["stopped"]), "final_error": float(sm.get("final_error", math.nan)),
            "event_reached_after": float(ev[-1].get("reached_after", math.nan))}


def _plan(task_name: str, opts: dict, folder: str) -> dict:
    from slosh_toolkit.planning.planner import PlanConfig
    from slosh_toolkit.planning.plan_run import plan_motion, replay_peak

    scenario, path, task = resolve_task(task_name, folder)
    params, plant, radius = _liquid(scenario, task, opts)
    kw = {}
    if "alpha_lim_deg" in opts:
        kw["alpha_lim"] = math.radians(opts["alpha_lim_deg"])
    if opts.get("robust", 0.0) > 0.0:
        r = opts["robust"]
        kw["wn_scales"] = (1.0 - r, 1.0 + r)
    mp = plan_motion(scenario=scenario, task=task, task_path=str(path) if path else None, cfg=PlanConfig(**kw),
                     params=params)
    peak = float(mp.alpha.max())
    if plant is not None:  # the plan replayed on the plant's liquid
        peak = replay_peak(mp.robot, mp.q[0], mp.qdd[:-1], params, mp.cfg.Ts, plant.wn / params.wn)
    return {**_peak_row(peak, mp.cfg.alpha_lim, radius), "motion_time": mp.motion_time, "stopped": True}


def _predict(opts: dict, folder: str) -> dict:
    from slosh_toolkit.files.logs import read_container_path
    from slosh_toolkit.liquid.paths import read_orientation
    from slosh_toolkit.liquid.prediction import predict
    from slosh_toolkit.liquid.pendulum import SloshParams

    p = Path(opts["path"])
    p = p if p.is_absolute() else Path(folder) / p
    t, pos = read_container_path(p)
    model = opts.get("model", "pendulum")
    quat = read_orientation(p, t, required=model == "rotating")  # a tilting container: its model (slosh predict)
    wn = opts["wn"] * opts.get("wn_scale", 1.0)
    params = SloshParams(wn, opts.get("xi", 0.01))
    fill = opts.get("fill")
    pred = predict(t, pos, params, radius=opts.get("radius"), settle=opts.get("settle"), model=model,
                   fill=fill, quat=quat, pivot_height=fill if fill is not None else 0.0)
    s = pred.summary()
    out = {"peak_alpha_deg": s["peak_alpha_deg"], "motion_time": float(pred.t_end - pred.t[0])}
    if "peak_wall_height" in s:
        out["peak_wall_height"] = s["peak_wall_height"]
    return out


def run_chunk(job: str, task: str | None, chunk: list[dict], folder: str, sims: dict | None = None) -> list[dict]:
    """:func:`run_one` for each options dict of ``chunk`` in turn (a worker's share of a sweep whose
    runs take milliseconds: one task per chunk, not per run)."""
    return [run_one(job, task, opts, folder, sims) for opts in chunk]


def run_one(job: str, task: str | None, opts: dict, folder: str, sims: dict | None = None) -> dict:
    """Run one point; returns the output columns (:data:`OUTPUTS`) and ``elapsed_s``. A failure
    of the run (an exception) is a row with ``status = "error"`` and its text. ``sims``: the
    simulators of the generated C code, ``{"c": the C engine, "python-c": the Python engine with the
    generated C solver}`` (``simulate(cfg, params=, plant_params=)`` each; the command line passes
    :data:`slosh_toolkit.codegen.c_engine.SWEEP_SIMULATORS`), for ``solver = "c"`` and ``engine = "c"``."""
    row = {k: (math.nan if kind == "float" else None if kind == "bool" else "") for k, (kind, _) in OUTPUTS.items()}
    t0 = time.perf_counter()
    try:
        if job == "simulate":
            out = _simulate(task, opts, folder, sims)
        elif job == "plan":
            out = _plan(task, opts, folder)
        else:
            out = _predict(opts, folder)
        row.update(out)
        fb = opts.get("freeboard")
        if fb is not None and math.isfinite(row["peak_wall_height"]):
            row["spills"] = bool(row["peak_wall_height"] > fb)
        row["status"] = "ok"
    except Exception as e:  # noqa: BLE001 - a run's failure is its row, never the sweep's end
        row["status"] = "error"
        last = traceback.extract_tb(e.__traceback__)[-1:] if e.__traceback__ else []
        where = f" ({Path(last[0].filename).name}:{last[0].lineno})" if last else ""
        row["error"] = f"{type(e).__name__}: {e}"[:2000] + where
    row["elapsed_s"] = time.perf_counter() - t0
    return row
