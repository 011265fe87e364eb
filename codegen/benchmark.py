"""Solver and step benchmarks (``slosh bench``): the generated C QCQP solver against its peers
on the same recorded instances, and the whole controller step in C.

Instances are the QCQPs the controller solved in closed-loop runs of the thesis scenarios
(``thesis-sim`` and ``thesis-exp`` at alpha_lim = 15, 10, 7 deg, spill constraint active and
inactive). The reference is the exact solve of :class:`slosh_toolkit.control.solvers.IpoptSolver` (ipopt at
1e-10, then the active set solved exactly). Timed on the same instances:

- ``generated_c``: ``slosh_ctrl_solve`` in a C loop (``slosh_ctrl_bench``: per instance the mean
  of 20 solves, the best of 5 such blocks, clock_gettime);
- ``python_binding``: the same C through ctypes with prebuilt pointers, per call;
- ``ipopt``: CasADi's ipopt through Python (the reference's first stage);
- ``clarabel``: the exact QCQP as an SOCP, Clarabel through Python (setup and solve);
- ``piqp_fallback``: the polygon QP by PIQP through Python (solve only);
- ``qocogen``: QOCOGEN's generated C for the same SOCP, in a C loop (update and solve,
  :mod:`slosh_toolkit.codegen.qocogen_peer`).

A failure is an instance the reference solved where the solver did not report success
(``unsolved``) or its joint acceleration differs from the reference's by more than 1e-6 rad/s^2
(``inexact``); the polygon fallback is conservative by design, so its failures count only
unsolved instances.

:func:`run_steps` times the whole controller step in C (task state, reference, QCQP step) for
the reactive and the shaped controller, replaying recorded closed-loop runs
(:mod:`slosh_toolkit.codegen.step_bench`).
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slosh_toolkit.control.qcqp import QCQPData

__all__ = ["BenchConfig", "record_instances", "run", "plot", "public", "StepBenchConfig", "run_steps", "TOL_U"]

TOL_U = 1e-6
PATHS = {"separable": 0, "active_set": 3, "interior_point": 1, "safe": 2}  # SLOSH_CTRL_PATH_*


@dataclass(frozen=True)
class BenchConfig:
    """Attributes: ``instances`` (at least this many are recorded, then a seeded subset of
    exactly this many is kept); ``limits_deg`` and ``scenarios`` of the recording runs;
    ``repeat`` solves per instance in the C loops; ``peers`` (skip slow or unavailable ones by
    leaving them out); ``seed``."""

    instances: int = 10000
    limits_deg: tuple[float, ...] = (15.0, 10.0, 7.0)
    scenarios: tuple[str, ...] = ("thesis-sim", "thesis-exp")
    repeat: int = 20
    peers: tuple[str, ...] = ("python_binding", "ipopt", "clarabel", "piqp_fallback", "qocogen")
    seed: int = 2017
    task: str | None = None  # a task file: its robot and container, recorded at limits_deg (docs/tasks.md)


def record_instances(cfg: BenchConfig, progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Run the closed loops (with the C step) and keep every solved step's QCQP and qd."""
    from tqdm import tqdm

    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.control.simulator import SimConfig, simulate

    specs = [(sc, d, t_max) for t_max in (12.0, 30.0) for sc in cfg.scenarios for d in cfg.limits_deg]
    qps, qds, total = [], [], 0
    factory = c_controller_factory()
    bar = tqdm(total=cfg.instances, desc="recording instances", disable=not progress, leave=False)
    if cfg.task is not None:  # the task once at each limit: at most cfg.instances of its steps
        specs = [(None, d, None) for d in cfg.limits_deg]
    for sc, d, t_max in specs:
        sim = (SimConfig.for_task(cfg.task, alpha_lim=math.radians(d), solver="c") if cfg.task is not None else
               SimConfig(scenario=sc, alpha_lim=math.radians(d), solver="c", t_max=t_max, controller="reactive"))
        r = simulate(sim, record_qp=True, controller_factory=factory)
        qps.append(r.attrs["qp"])
        qds.append(r.attrs["qp_qd"])
        total += r.attrs["qp"].shape[0]
        bar.update(min(r.attrs["qp"].shape[0], max(cfg.instances - bar.n, 0)))
        if total >= cfg.instances:
            break
    bar.close()
    qp, qd = np.vstack(qps), np.vstack(qds)
    if qp.shape[0] > cfg.instances:
        keep = np.sort(np.random.default_rng(cfg.seed).choice(qp.shape[0], cfg.instances, replace=False))
        qp, qd = qp[keep], qd[keep]
    if qp.shape[0] < cfg.instances and cfg.task is None:
        from slosh_toolkit.errors import InputError

        raise InputError(f"the recorded runs gave {qp.shape[0]} instances, fewer than --instances {cfg.instances}")
    return qp, qd


def _stats(us: np.ndarray) -> dict:
    """:func:`slosh_toolkit.files.stats.stats` of times in microseconds, keys ending in ``_us``."""
    from slosh_toolkit.files.stats import stats

    return {f"{k}_us": v for k, v in stats(us).items()}


def _summary(us: np.ndarray, u: np.ndarray, ok: np.ndarray, ref: dict, exact: bool = True) -> dict:
    """Times, failures (the reference solved, the solver did not, or, for an exact solver, its
    u is more than 1e-6 rad/s^2 off), and the inexact count and largest difference."""
    ref_u, ref_ok = ref["u"], ref["ok"]
    both = ok & ref_ok
    diff = np.max(np.abs(u[both] - ref_u[both]), axis=1) if both.any() else np.zeros(0)
    unsolved = int(np.sum(ref_ok & ~ok))
    inexact = int(np.sum(diff > TOL_U))
    return {**_stats(us), "failures": unsolved + (inexact if exact else 0), "unsolved": unsolved,
            "inexact": inexact, "max_abs_diff": float(np.max(diff)) if diff.size else math.nan,
            "solved": int(ok.sum())}


def _clarabel(d: QCQPData) -> tuple[np.ndarray | None, float]:
    import clarabel
    from scipy import sparse

    sc = float(np.max(d.h))
    P = sparse.csc_matrix(np.diag(d.h / sc))
    q = d.g / sc
    rows = [np.eye(4), -np.eye(4), d.M, -d.M]
    b = [d.ub, -d.lb, d.uhi, -d.ulo]
    cones = [clarabel.NonnegativeConeT(8 + 2 * d.u0.size)]
    if d.spill_active:
        p2, t2, xc, yc, r2 = d.ell
        S = np.zeros((3, 4))
        S[1, 0], S[2, 1] = -math.sqrt(p2), -math.sqrt(t2)
        rows.append(S)
        b.append(np.array([math.sqrt(max(r2, 0.0)), -math.sqrt(p2) * xc, -math.sqrt(t2) * yc]))
        cones.append(clarabel.SecondOrderConeT(3))
    A = sparse.csc_matrix(np.vstack(rows))
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-10
    t0 = time.perf_counter()
    s = clarabel.DefaultSolver(P, q, A, np.concatenate(b), cones, st)
    sol = s.solve()
    us = (time.perf_counter() - t0) * 1e6
    ok = str(sol.status) in ("Solved", "SolverStatus.Solved")
    return (np.array(sol.x) if ok else None), us


def _reference(datas: list[QCQPData], progress: bool) -> dict:
    """The exact reference of every instance: u, solved (and polished), ipopt's time, and
    whether the spill constraint is active at the optimum."""
    from tqdm import tqdm

    from slosh_toolkit.control.solvers import IpoptSolver, Status

    n = len(datas)
    ref = IpoptSolver()
    out = {"u": np.zeros((n, datas[0].u0.size)), "ok": np.zeros(n, bool), "us": np.zeros(n), "active": np.zeros(n, bool)}
    for i, d in enumerate(tqdm(datas, desc="reference (ipopt + exact active set)", disable=not progress, leave=False)):
        t0 = time.perf_counter()
        r = ref.solve(d)
        out["us"][i] = (time.perf_counter() - t0) * 1e6
        out["ok"][i] = r.status == Status.SOLVED and bool(r.info.get("polished"))
        out["u"][i] = r.u
        out["active"][i] = (d.spill_active and out["ok"][i]
                            and abs(d.spill_value(r.a)) <= 1e-9 * max(d.ell[4], 1e-300))
    return out


def _generated_c(res: dict, ref: dict) -> dict:
    """The C loop's summary, with its paths and the medians by path."""
    active = ref["active"]
    g = _summary(res["ns"] / 1e3, res["u"], res["status"] == 0, ref)
    g["paths"] = {name: int(np.sum(res["path"] == p)) for name, p in PATHS.items()}
    g["median_us_by_path"] = {k: float(np.median(res["ns"][res["path"] == p] / 1e3))
                              for k, p in PATHS.items() if k != "safe" and np.any(res["path"] == p)}
    g["median_us_spill_active"] = float(np.median(res["ns"][active] / 1e3)) if active.any() else None
    return g


def _python_binding(shared: Path, qcfg, params, qp: np.ndarray, qd: np.ndarray, ref: dict) -> dict:
    """The generated C through its ctypes binding, timed per call."""
    from slosh_toolkit.codegen.ctrl_binding import CController

    n = qp.shape[0]
    cc = CController(shared, qcfg.vector(), params.vector())
    us, uu, ok = np.zeros(n), np.zeros((n, qd.shape[1])), np.zeros(n, bool)
    for i in range(n):
        t0 = time.perf_counter()
        _, uu[i], st = cc.solve_vector(qp[i], qd[i])
        us[i] = (time.perf_counter() - t0) * 1e6
        ok[i] = st == 0
    return _summary(us, uu, ok, ref)


def _python_peer(name: str, datas: list[QCQPData], ref: dict, progress: bool) -> dict:
    """Clarabel (``"clarabel"``) or the PIQP polygon (``"piqp_fallback"``) on every instance."""
    from tqdm import tqdm

    from slosh_toolkit.control.solvers import PolygonSolver

    n = len(datas)
    ps = PolygonSolver(16)
    us, uu, ok = np.zeros(n), np.zeros((n, datas[0].u0.size)), np.zeros(n, bool)
    desc = "clarabel" if name == "clarabel" else "piqp polygon"
    for i, d in enumerate(tqdm(datas, desc=desc, disable=not progress, leave=False)):
        if name == "clarabel":
            a, us[i] = _clarabel(d)
            ok[i] = a is not None
            uu[i] = d.u_of(a) if ok[i] else np.nan
        else:
            s = ps.solve(d)
            us[i], ok[i] = s.solve_us, s.status == 0
            uu[i] = s.u
    return _summary(us, uu, ok, ref, exact=name == "clarabel")


def _qocogen(qp: np.ndarray, datas: list[QCQPData], work: Path, repeat: int, ref: dict) -> dict:
    """QOCOGEN's generated C in a C loop; ``{"error": ...}`` when it cannot run here."""
    try:
        from slosh_toolkit.codegen.qocogen_peer import run_qocogen

        # QOCO's SOCP needs a non-empty cone: instances whose spill constraint is already
        # infeasible (r2 <= 0) count as unsolved for it (the reference does not solve them either)
        n = qp.shape[0]
        valid = np.array([bool(np.all(np.isfinite(v[:62]))) and v[62] > 0 for v in qp])
        q = run_qocogen(qp[valid], work / "qocogen", repeat=repeat)
        uu, ok, ns = np.full((n, 6), np.nan), np.zeros(n, bool), np.full(n, np.nan)
        idx = np.flatnonzero(valid)
        uu[idx] = np.array([datas[i].u_of(a) for i, a in zip(idx, q["a"])])
        ok[idx] = np.asarray(q["solved"], bool)
        ns[idx] = q["ns"]
        return _summary(ns / 1e3, uu, ok, ref)
    except (ImportError, RuntimeError, OSError, ValueError) as e:
        return {"error": f"{e.__class__.__name__}: {str(e)[:300]}"}


def _cell(cfg: BenchConfig):
    """The robot, QCQP configuration and liquid the instances come from (the thesis cell, or the
    task's)."""
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.robots.irb140 import IRB140
    from slosh_toolkit.robots.scenarios import get_container

    if cfg.task is None:
        return IRB140(), QCQPConfig(), get_container("mug").params()
    from slosh_toolkit.control.simulator import SimConfig
    from slosh_toolkit.robots.task import load_task
    from slosh_toolkit.control.task_run import task_controller_config

    task = load_task(cfg.task)
    robot = task.robot_model()
    return robot, task_controller_config(task, robot, SimConfig.for_task(cfg.task)).qcqp, task.params()


def run(cfg: BenchConfig, progress: bool = False, workdir: str | Path | None = None) -> dict:
    """Record the instances, solve them with the reference and time every peer of ``cfg.peers``.

    Returns
    -------
    dict
        JSON-ready results (:func:`public`) and, under keys starting with ``_``, the arrays of
        the figure (:func:`plot`).
    """
    from slosh_toolkit.codegen.bench_io import run_bench
    from slosh_toolkit.codegen.ctrl_generator import build_bench, generate_controller
    from slosh_toolkit.extras import require

    if "clarabel" in cfg.peers:  # QOCOGEN without the extra is reported as unavailable (_qocogen)
        require("bench", "the Clarabel peer of the solver benchmark")
    if workdir is None:  # a private folder that goes with the run, also on success
        with tempfile.TemporaryDirectory(prefix="slosh-bench-") as tmp:
            return run(cfg, progress, tmp)
    work = Path(workdir)
    qp, qd = record_instances(cfg, progress)
    n = qp.shape[0]
    robot, qcfg, params = _cell(cfg)
    datas = [QCQPData.from_flat(v) for v in qp]
    ref = _reference(datas, progress)
    gen = generate_controller(work / "ctrl", robot, qcfg, params, hil_target=False)
    res, _ = run_bench(build_bench(gen), qp, qd, np.array(qcfg.qdd_max), work, repeat=cfg.repeat)
    solvers = {"generated_c": _generated_c(res, ref)}
    if "python_binding" in cfg.peers:
        solvers["python_binding"] = _python_binding(gen.libraries.shared, qcfg, params, qp, qd, ref)
    if "ipopt" in cfg.peers:
        nok = int(np.sum(~ref["ok"]))
        solvers["ipopt"] = {**_stats(ref["us"]), "failures": nok, "unsolved": nok,
                            "inexact": 0, "max_abs_diff": 0.0, "solved": int(ref["ok"].sum()),
                            "note": "the reference: ipopt, then the exact active set; its failures are the "
                                    "instances no command solves (spill constraint already infeasible)"}
    for name in ("clarabel", "piqp_fallback"):
        if name in cfg.peers:
            solvers[name] = _python_peer(name, datas, ref, progress)
    if "qocogen" in cfg.peers:
        solvers["qocogen"] = (_qocogen(qp, datas, work, cfg.repeat, ref) if datas[0].u0.size == 6 else
                              {"error": "the QOCOGEN peer is written for 6 joints"})
    c_med = solvers["generated_c"]["median_us"]
    for k, v in solvers.items():
        if "median_us" in v and k != "generated_c":
            v["ratio_to_generated_c"] = v["median_us"] / c_med
    active = ref["active"]
    return {"instances": n, "spill_active": int(active.sum()), "spill_inactive": int(n - active.sum()),
            "reference_solved": int(ref["ok"].sum()), "solvers": solvers, "config": asdict(cfg),
            "_c_us": res["ns"] / 1e3, "_paths": res["path"], "_active": active}


def plot(res: dict, path: str | Path) -> Path:
    """The distribution figure: generated C solve times by path, and every solver's median and p99."""
    from slosh_toolkit.files.plotting import plt, save_figure

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), layout="constrained")
    c_us = res["_c_us"]
    paths = res["_paths"]
    bins = np.logspace(np.log10(max(c_us.min(), 1e-3)), np.log10(c_us.max() + 1e-9), 60)
    for lab, p in PATHS.items():
        sel = paths == p
        lab = lab.replace("_", " ") + (" command" if lab == "safe" else " path")
        if sel.any():
            axes[0].hist(c_us[sel], bins=bins, alpha=0.7, label=f"{lab} ({sel.sum()})")
    axes[0].set_xscale("log")
    from matplotlib.ticker import NullFormatter

    axes[0].xaxis.set_minor_formatter(NullFormatter())  # the decades only: minor labels overlap
    axes[0].set_xlabel("generated C solve time [us] (C loop)")
    axes[0].set_ylabel("instances")
    axes[0].legend(fontsize=8)
    names = [k for k, v in res["solvers"].items() if "median_us" in v]
    med = [res["solvers"][k]["median_us"] for k in names]
    p99 = [res["solvers"][k]["p99_us"] for k in names]
    y = np.arange(len(names))
    axes[1].barh(y - 0.2, med, 0.4, label="median")
    axes[1].barh(y + 0.2, p99, 0.4, label="p99")
    axes[1].set_yticks(y, names)
    axes[1].set_xscale("log")
    axes[1].set_xlabel("time per solve [us]")
    axes[1].legend(fontsize=8)
    for a in axes:
        a.grid(alpha=0.3, which="both")
    out = Path(path)
    save_figure(fig, out)
    return out


def public(res: dict) -> dict:
    """The results without the arrays (keys starting with ``_``)."""
    return {k: v for k, v in res.items() if not k.startswith("_")}


@dataclass(frozen=True)
class StepBenchConfig:
    """Attributes: ``controllers``; ``runs``: (scenario, alpha_lim [deg]) replayed for each;
    ``repeat``: replays of each run (the per-step minimum is reported, machine noise removed);
    ``t_max`` [s] of the recorded runs."""

    controllers: tuple = ("reactive", "shaped")
    runs: tuple = (("thesis-sim", 15.0), ("thesis-sim", 10.0), ("thesis-sim", 7.0), ("thesis-sim", 5.0),
                   ("thesis-exp", 7.0))
    repeat: int = 50
    t_max: float = 20.0


def _stats_us(ns: np.ndarray) -> dict:
    from slosh_toolkit.files.stats import stats

    return {**stats(np.asarray(ns, float) * 1e-3), "steps": int(np.size(ns))}


def run_steps(cfg: StepBenchConfig, workdir: str | Path | None = None, progress: bool = False) -> dict:
    """Record each run with the controller (generated C step in the loop), replay it in C.

    Returns
    -------
    dict
        ``config``, ``runs`` (per run: times [us], mode, max |du| against the recorded run; ``motion``:
        the times of the steps up to arrival) and ``controllers`` (all steps of each controller, and
        ``motion``).
    """
    from tqdm import tqdm

    import functools

    from slosh_toolkit.codegen.c_solver import c_solver
    from slosh_toolkit.codegen.mpc_binding import c_axis_solvers
    from slosh_toolkit.codegen.step_bench import build_step_bench, run_step_bench, write_step_input
    from slosh_toolkit.control.controller import make_controller
    from slosh_toolkit.control.simulator import SimConfig, simulate

    with tempfile.TemporaryDirectory(prefix="slosh-stepbench-") as tmp:
        folder = Path(workdir) if workdir is not None else Path(tmp)
        exe = build_step_bench(folder / "step_bench")
        rows = []
        combos = [(c, sc, lim) for c in cfg.controllers for sc, lim in cfg.runs]
        for ctrl, sc, lim in tqdm(combos, disable=not progress, leave=False, unit="run"):
            sim_cfg = SimConfig(scenario=sc, alpha_lim=math.radians(lim), solver="c", controller=ctrl, t_max=cfg.t_max)
            # the shaping rule alone (the per-cycle step the benchmark replays; the mode oracle's start-up
            # simulation is not part of a cycle)
            res = simulate(sim_cfg, controller_factory=functools.partial(make_controller, solver_factory=c_solver,
                                                                         mpc_solvers=c_axis_solvers))
            inp = write_step_input(folder / f"step_{ctrl}_{sc}_{lim:g}.bin", res, sim_cfg.controller_config(),
                                   res.params, res.x_target)
            out = run_step_bench(exe, inp, cfg.repeat)
            T = res.motion_time()  # the steps of the motion (to arrival), beside all of them
            moving = out["ns"][:int(math.ceil(T / sim_cfg.qcqp_period)) + 1] if math.isfinite(T) else out["ns"]
            rows.append({"controller": ctrl, "scenario": sc, "alpha_lim_deg": lim, "mode": res.attrs["mode"],
                         "max_abs_du": float(np.max(np.abs(out["u"] - res.qdd))), **_stats_us(out["ns"]),
                         "motion": _stats_us(moving), "_ns": out["ns"], "_moving": moving})
    summary = {}
    for ctrl in cfg.controllers:
        ns = np.concatenate([r["_ns"] for r in rows if r["controller"] == ctrl])
        moving = np.concatenate([r["_moving"] for r in rows if r["controller"] == ctrl])
        summary[ctrl] = {**_stats_us(ns), "motion": _stats_us(moving)}
    for r in rows:
        r.pop("_ns")
        r.pop("_moving")
    return {"config": asdict(cfg), "runs": rows, "controllers": summary}
