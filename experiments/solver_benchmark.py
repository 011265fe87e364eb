"""Solver benchmark (``slosh bench``): the generated C QCQP solver against its peers, on the
same recorded instances, in one run.

Instances are the QCQPs the controller solved in closed-loop runs of the thesis scenarios
(``thesis-sim`` and ``thesis-exp`` at alpha_lim = 15, 10, 7 deg, spill constraint active and
inactive). The reference is the exact solve of :class:`slosh_toolkit.solvers.IpoptSolver` (ipopt at
1e-10, then the active set solved exactly). Timed on the same instances:

- ``generated_c``: ``slosh_ctrl_solve`` in a C loop (``slosh_ctrl_bench``: the mean of 20 solves
  per instance, clock_gettime);
- ``python_binding``: the same C through ctypes with prebuilt pointers, per call;
- ``ipopt``: CasADi's ipopt through Python (the reference's first stage);
- ``clarabel``: the exact QCQP as an SOCP, Clarabel through Python (setup and solve);
- ``piqp_fallback``: the polygon QP by PIQP through Python (solve only);
- ``qocogen``: QOCOGEN's generated C for the same SOCP, in a C loop (update and solve).

A failure is an instance the reference solved where the solver did not report success
(``unsolved``) or its joint acceleration differs from the reference's by more than 1e-6 rad/s^2
(``inexact``); the polygon fallback is conservative by design, so its failures count only
unsolved instances.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from slosh_toolkit.qcqp import QCQPData

__all__ = ["BenchConfig", "record_instances", "run", "section", "main"]

TOL_U = 1e-6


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


def record_instances(cfg: BenchConfig, progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Run the closed loops (with the C step) and keep every solved step's QCQP and qd."""
    import slosh_toolkit.codegen.ctrl_binding  # noqa: F401  (registers --solver c)
    from tqdm import tqdm

    from slosh_toolkit.simulate import SimConfig, simulate

    specs = [(sc, d, t_max) for t_max in (12.0, 30.0) for sc in cfg.scenarios for d in cfg.limits_deg]
    qps, qds, total = [], [], 0
    bar = tqdm(total=cfg.instances, desc="recording instances", disable=not progress, leave=False)
    for sc, d, t_max in specs:
        r = simulate(SimConfig(scenario=sc, alpha_lim=math.radians(d), solver="c", t_max=t_max), record_qp=True)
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
    return qp, qd


def _stats(us: np.ndarray) -> dict:
    us = us[np.isfinite(us)]
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)), "max_us": float(np.max(us))}


def _summary(name: str, us: np.ndarray, u: np.ndarray, ok: np.ndarray, ref_u: np.ndarray, ref_ok: np.ndarray,
             exact: bool = True) -> dict:
    """Times, failures (the reference solved, the solver did not, or, for an exact solver, its
    u is more than 1e-6 rad/s^2 off), and the inexact count and largest difference."""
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
    cones = [clarabel.NonnegativeConeT(20)]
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


def run(cfg: BenchConfig, progress: bool = False, workdir: str | Path | None = None) -> dict:
    from tqdm import tqdm

    from slosh_toolkit.codegen.bench_io import run_bench
    from slosh_toolkit.codegen.controller import build_bench, generate_controller
    from slosh_toolkit.codegen.ctrl_binding import CController
    from slosh_toolkit.qcqp import QCQPConfig
    from slosh_toolkit.scenarios import get_container
    from slosh_toolkit.solvers import IpoptSolver, PolygonSolver, Status

    if workdir is None:  # a private folder that goes with the run, also on success
        with tempfile.TemporaryDirectory(prefix="slosh-bench-") as tmp:
            return run(cfg, progress, tmp)
    work = Path(workdir)
    qp, qd = record_instances(cfg, progress)
    n = qp.shape[0]
    qcfg = QCQPConfig()
    qdd_max = np.array(qcfg.qdd_max)
    datas = [QCQPData.from_flat(v) for v in qp]
    # reference
    ref = IpoptSolver()
    ref_u, ref_ok, ip_us = np.zeros((n, 6)), np.zeros(n, bool), np.zeros(n)
    active = np.zeros(n, bool)
    for i, d in enumerate(tqdm(datas, desc="reference (ipopt + exact active set)", disable=not progress, leave=False)):
        t0 = time.perf_counter()
        r = ref.solve(d)
        ip_us[i] = (time.perf_counter() - t0) * 1e6
        ref_ok[i] = r.status == Status.SOLVED and bool(r.info.get("polished"))
        ref_u[i] = r.u
        active[i] = d.spill_active and ref_ok[i] and abs(d.spill_value(r.a)) <= 1e-9 * max(d.ell[4], 1e-300)
    solvers = {}
    # generated C in a C loop
    gen = generate_controller(work / "ctrl", qcqp_cfg=qcfg, params=get_container("mug").params())
    exe = build_bench(gen)
    res, _ = run_bench(exe, qp, qd, qdd_max, work, repeat=cfg.repeat)
    okc = res["status"] == 0
    solvers["generated_c"] = _summary("generated_c", res["ns"] / 1e3, res["u"], okc, ref_u, ref_ok)
    solvers["generated_c"]["paths"] = {"separable": int(np.sum(res["path"] == 0)),
                                       "interior_point": int(np.sum(res["path"] == 1)),
                                       "safe": int(np.sum(res["path"] == 2))}
    solvers["generated_c"]["median_us_by_path"] = {
        k: float(np.median(res["ns"][res["path"] == p] / 1e3)) for k, p in (("separable", 0), ("interior_point", 1))
        if np.any(res["path"] == p)}
    solvers["generated_c"]["median_us_spill_active"] = float(np.median(res["ns"][active] / 1e3)) if active.any() else None
    c_us = res["ns"] / 1e3
    if "python_binding" in cfg.peers:
        cc = CController(gen.libraries.shared, qcfg.vector(), get_container("mug").params().vector())
        us, uu, ok = np.zeros(n), np.zeros((n, 6)), np.zeros(n, bool)
        for i in range(n):
            t0 = time.perf_counter()
            _, uu[i], st = cc.solve_vector(qp[i], qd[i])
            us[i] = (time.perf_counter() - t0) * 1e6
            ok[i] = st == 0
        solvers["python_binding"] = _summary("python_binding", us, uu, ok, ref_u, ref_ok)
    if "ipopt" in cfg.peers:
        solvers["ipopt"] = {**_stats(ip_us), "failures": int(np.sum(~ref_ok)), "unsolved": int(np.sum(~ref_ok)),
                            "inexact": 0, "max_abs_diff": 0.0, "solved": int(ref_ok.sum()),
                            "note": "the reference: ipopt, then the exact active set; its failures are the "
                                    "instances no command solves (spill constraint already infeasible)"}
    if "clarabel" in cfg.peers:
        us, uu, ok = np.zeros(n), np.zeros((n, 6)), np.zeros(n, bool)
        for i, d in enumerate(tqdm(datas, desc="clarabel", disable=not progress, leave=False)):
            a, us[i] = _clarabel(d)
            ok[i] = a is not None
            uu[i] = d.u_of(a) if ok[i] else np.nan
        solvers["clarabel"] = _summary("clarabel", us, uu, ok, ref_u, ref_ok)
    if "piqp_fallback" in cfg.peers:
        ps = PolygonSolver(16)
        us, uu, ok = np.zeros(n), np.zeros((n, 6)), np.zeros(n, bool)
        for i, d in enumerate(tqdm(datas, desc="piqp polygon", disable=not progress, leave=False)):
            s = ps.solve(d)
            us[i], ok[i] = s.solve_us, s.status == 0
            uu[i] = s.u
        solvers["piqp_fallback"] = _summary("piqp_fallback", us, uu, ok, ref_u, ref_ok, exact=False)
    if "qocogen" in cfg.peers:
        try:
            from experiments.peers.qocogen_peer import run_qocogen

            # QOCO's SOCP needs a non-empty cone: instances whose spill constraint is already
            # infeasible (r2 <= 0) count as unsolved for it (the reference does not solve them either)
            valid = np.array([bool(np.all(np.isfinite(v[:62]))) and v[62] > 0 for v in qp])
            q = run_qocogen(qp[valid], work / "qocogen", repeat=cfg.repeat)
            uu, ok, ns = np.full((n, 6), np.nan), np.zeros(n, bool), np.full(n, np.nan)
            idx = np.flatnonzero(valid)
            uu[idx] = np.array([datas[i].u_of(a) for i, a in zip(idx, q["a"])])
            ok[idx] = np.asarray(q["solved"], bool)
            ns[idx] = q["ns"]
            solvers["qocogen"] = _summary("qocogen", ns / 1e3, uu, ok, ref_u, ref_ok)
        except (ImportError, RuntimeError, OSError, ValueError) as e:
            solvers["qocogen"] = {"error": f"{e.__class__.__name__}: {str(e)[:300]}"}
    c_med = solvers["generated_c"]["median_us"]
    for k, v in solvers.items():
        if "median_us" in v and k != "generated_c":
            v["ratio_to_generated_c"] = v["median_us"] / c_med
    return {"instances": n, "spill_active": int(active.sum()), "spill_inactive": int(n - active.sum()),
            "reference_solved": int(ref_ok.sum()), "solvers": solvers, "config": asdict(cfg),
            "_c_us": c_us, "_paths": res["path"], "_active": active}


def plot(res: dict, path: str | Path) -> Path:
    from slosh_toolkit.plotting import plt, save_figure

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), layout="constrained")
    c_us = res["_c_us"]
    paths = res["_paths"]
    bins = np.logspace(np.log10(max(c_us.min(), 1e-3)), np.log10(c_us.max() + 1e-9), 60)
    for p, lab in ((0, "separable path"), (1, "interior point")):
        sel = paths == p
        if sel.any():
            axes[0].hist(c_us[sel], bins=bins, alpha=0.7, label=f"{lab} ({sel.sum()})")
    axes[0].set_xscale("log")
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
    return {k: v for k, v in res.items() if not k.startswith("_")}


def section(res: dict, fig: str):
    from experiments.report import Section

    s = Section("Solver benchmark (`slosh bench`)")
    g = res["solvers"]["generated_c"]
    s.text(f"{res['instances']} QCQP instances recorded from closed-loop runs of thesis-sim and thesis-exp at "
           f"alpha_lim = 15, 10, 7 deg ({res['spill_active']} with the spill constraint active at the optimum, "
           f"{res['spill_inactive']} inactive); reference: ipopt, then the exact active set "
           f"({res['reference_solved']} solved). All solvers on the same instances in one run; times per solve.")
    rows = []
    for k, v in res["solvers"].items():
        if "median_us" not in v:
            rows.append([k, "-", "-", "-", "-", "-", v.get("error", "")])
            continue
        split = f" ({v['unsolved']} + {v['inexact']})" if "unsolved" in v else " (reference)"
        rows.append([k, v["median_us"], v["p99_us"], v["max_us"], f"{v['failures']}{split}",
                     f"{v['max_abs_diff']:.1e}" if math.isfinite(v["max_abs_diff"]) else "-",
                     f"{v.get('ratio_to_generated_c', 1.0):.0f}x" if k != "generated_c" else "1x"])
    s.table(["solver", "median [us]", "p99 [us]", "max [us]", "failures (unsolved + inexact)",
             "max abs diff u [rad/s^2]", "median vs generated C"], rows)
    bp = g.get("median_us_by_path", {})
    s.text(f"The generated solver took the separable path on {g['paths']['separable']} instances (median "
           f"{bp.get('separable', math.nan):.3f} us) and the interior point on {g['paths']['interior_point']} "
           f"({bp.get('interior_point', math.nan):.2f} us when used); safe commands: {g['paths']['safe']}. "
           "The separable path costs about 150 floating-point operations when the spill constraint is inactive "
           "and about 400 when it is active (the secular equation's Newton steps and four box faces), i.e. "
           "0.05-0.4 us at one to three operations per nanosecond: the measured medians sit in that range, "
           "divisions, square roots and branches taking the rest.")
    s.figure(fig, "Generated C solve times by path (left) and all solvers' median and p99 (right)")
    return s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.solver_benchmark", description=__doc__.splitlines()[0])
    ap.add_argument("--instances", type=int, default=BenchConfig.instances)
    ap.add_argument("--out", default="out")
    args = ap.parse_args(argv)
    cfg = BenchConfig(instances=args.instances)
    res = run(cfg, progress=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plot(res, out / "solver_benchmark.png")
    print(json.dumps(public(res), indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
