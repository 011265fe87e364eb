"""``slosh codegen``: the real-time controller step as C99 (``slosh_ctrl_*``).

Pipeline (one stage per function, like cvxpygen's generator / writer / compiler):

1. :func:`emit_data` - the per-step problem data, :func:`slosh_toolkit.control.qcqp.data_function` (the same
   CasADi Function the Python controller evaluates), through CasADi's CodeGenerator;
2. :func:`write_solver` - the API header ``slosh_ctrl.h`` (layouts of :mod:`slosh_toolkit.files.layouts`,
   sizes from step 1) and ``slosh_ctrl_solver.h`` (tolerances, the data function's name) from
   templates; the QCQP solver itself is plain C, ``codegen/runtime/slosh_ctrl.c``;
3. :func:`write_project` - a CMakeLists.txt for users who embed the controller, and a
   ``slosh_ctrl_config.h`` with the configuration the sources were generated for;
4. :func:`build` - shared and static libraries with strict C99 flags.

The configuration (task limits, alpha_lim, weights) and the liquid parameters are run-time
inputs of ``slosh_ctrl_init``; ``slosh_ctrl_config.h`` records the values of this generation
as defaults (``%.17g``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

from slosh_toolkit.codegen.build import Libraries, compile_libraries
from slosh_toolkit.codegen.emit import EmittedFunction, emit_casadi
from slosh_toolkit.codegen.templating import render
from slosh_toolkit.control import solvers as _solvers

__all__ = ["GeneratedController", "SolverOptions", "emit_data", "write_solver", "write_project", "build",
           "generate_controller", "cached_controller", "build_bench", "copy_runtime"]

CG_BASENAME = "slosh_ctrl_data"
BASENAME = "slosh_ctrl"


@dataclass(frozen=True)
class SolverOptions:
    """Options of the generated solver.

    Attributes
    ----------
    max_iter : int
        Interior-point iterations at most (the bound on the solve time).
    tol : float
        Interior-point tolerance on the scaled primal and dual residuals and the
        complementarity; the active set is then polished exactly.
    feas_tol : float
        Feasibility tolerance of the separable path's joint-row check (relative).
    m_limit : float
        Entries of J^-1 beyond this count as a singular configuration.
    calm_eps : float
        Weight of tracking in the calmest command.
    polish_iterations : int
        Newton iterations of the interior point's active-set polish at most.

    The defaults are the Python reference's constants (:data:`slosh_toolkit.control.solvers.TOL` etc.).
    """

    max_iter: int = 30
    tol: float = _solvers.TOL
    feas_tol: float = _solvers.FEAS_TOL
    m_limit: float = _solvers.M_LIMIT
    calm_eps: float = _solvers.CALM_EPS
    polish_iterations: int = _solvers.POLISH_ITERATIONS


@dataclass(frozen=True)
class GeneratedController:
    """The generated files and, after :func:`build`, the libraries."""

    folder: Path
    sources: tuple[Path, ...]
    header: Path
    libraries: Libraries | None = None
    functions: tuple[EmittedFunction, ...] = ()  # the CasADi Functions in the data file: data, task, plant
    n_joints: int = 6  # the robot's


CG_FUNCTIONS = ("slosh_ctrl_cg_data", "slosh_ctrl_cg_task", "slosh_ctrl_cg_plant")


def emit_data(out: Path, robot) -> tuple[Path, Path, tuple[EmittedFunction, ...]]:
    """Stage 1: every CasADi Function of the generated C, registered once in one CodeGenerator
    with one prefix (``slosh_ctrl_cg_``): the problem data (:func:`slosh_toolkit.control.qcqp.data_function`),
    and for the HIL target and the step benchmark ``task_state(q, qd) -> x, v`` and the
    prediction ``plant_step`` (:func:`slosh_toolkit.control.plant.plant_function`). Returns the C file, its
    header and the emitted Functions in the order of :data:`CG_FUNCTIONS`."""
    from slosh_toolkit.control.plant import plant_function
    from slosh_toolkit.control.qcqp import data_function

    fns = dict(zip(CG_FUNCTIONS, (data_function(robot), robot.task_state, plant_function(robot))))
    c, h, emitted = emit_casadi(fns, out, CG_BASENAME, "slosh_ctrl_cg_")
    return c, h, tuple(emitted)


def layout_context(n_joints: int = 6) -> dict:
    """The layouts of :mod:`slosh_toolkit.files.layouts` as the header template wants them: ``dims``
    (the dimensions), ``arrays`` (layouts of doubles: size macro, offset macros) and ``structs``
    (the C structs, members from the tables)."""
    from slosh_toolkit.files import layouts as L

    def fields(lay):
        return [{"name": f.name, "length": f.length, "unit": f.unit, "meaning": f.meaning, "ctype": f.ctype,
                 "offset": lay.offset(f.name), "macro": lay.macro(f.name),
                 "dims": f"[{f.length}]" if f.length > 1 else ""} for f in lay.fields]

    def table(lay):
        return {"name": lay.name, "struct": lay.struct, "meaning": lay.meaning, "size": lay.size,
                "size_macro": f"SLOSH_CTRL_N{lay.name.upper()}", "fields": fields(lay)}

    J = L.for_joints(n_joints)
    dims = {k: getattr(L, k) for k in ("NA", "NX", "NP", "NPRM", "NELL", "NCOEFF")}
    dims.update({"NQ": J.n, "NCON": J.NCON})
    arrays = [table(lay) for lay in J.LAYOUTS if all(f.ctype == "double" for f in lay.fields)]
    structs = [table(lay) for lay in J.LAYOUTS if lay.struct]
    return {"dims": dims, "arrays": arrays, "structs": structs}


def write_solver(out: Path, data: EmittedFunction, cg_header: str, opts: SolverOptions,
                 n_joints: int = 6) -> tuple[Path, Path]:
    """Stage 2: the API header and the solver's constants from the templates, the solver itself
    (plain C, ``codegen/runtime/slosh_ctrl.c``) copied beside them."""
    from slosh_toolkit import __version__

    ctx = {"version": __version__, "cg_header": cg_header, "data_fn": data.name, "max_iter": opts.max_iter,
           "tol": opts.tol, "feas_tol": opts.feas_tol, "m_limit": opts.m_limit, "calm_eps": opts.calm_eps,
           "polish_iterations": opts.polish_iterations,
           "sz_arg": max(data.sz_arg, 1), "sz_res": max(data.sz_res, 1), "sz_iw": max(data.sz_iw, 1),
           "sz_w": max(data.sz_w, 1), **layout_context(n_joints)}
    h = out / f"{BASENAME}.h"
    h.write_text(render("slosh_ctrl.h.j2", **ctx))
    (out / f"{BASENAME}_solver.h").write_text(render("slosh_ctrl_solver.h.j2", **ctx))
    c, _ = copy_runtime(out, (f"{BASENAME}.c", f"{BASENAME}_dual.h"))
    return c, h


def write_project(out: Path, sources: list[Path], cfg_vector, prm, executables: list[dict] | None = None,
                  controller: str = "shaped", shaping=None) -> None:
    """Stage 3: CMakeLists.txt and the configuration header."""
    from slosh_toolkit.control.shaping import ShapingConfig

    shaping = ShapingConfig() if shaping is None else shaping
    (out / "CMakeLists.txt").write_text(render("CMakeLists.txt.j2", project="slosh_ctrl", library="slosh_ctrl",
                                               sources=[s.name for s in sources], executables=executables or []))
    vals = [float(v) for v in cfg_vector]
    (out / "slosh_ctrl_config.h").write_text(render(
        "slosh_ctrl_config.h.j2", cfg=[v if math.isfinite(v) else ("INFINITY" if v > 0 else "(-INFINITY)") for v in vals],
        prm=[float(v) for v in prm], n_cfg=len(vals), controller=1 if controller == "shaped" else 0,
        shaping=[float(v) for v in shaping.vector()]))


def build(gen: GeneratedController, extra_flags: tuple[str, ...] = ()) -> GeneratedController:
    """Stage 4: compile ``libslosh_ctrl.so`` and ``libslosh_ctrl.a``."""
    libs = compile_libraries(list(gen.sources), gen.folder, "slosh_ctrl", opt="-O2", extra_flags=extra_flags)
    return replace(gen, libraries=libs)


RUNTIME = Path(__file__).with_name("runtime")
# the HIL target's own sources (slosh_toolkit.codegen.hil.target writes them beside the controller)
HIL_TARGET_SOURCES = ("slosh_hil_target.c", "slosh_hil_packet.c", "slosh_hmac.c",
                      "slosh_est.c", "slosh_est_cg.c",  # the camera feedback's filter (codegen/est_generator.py)
                      "slosh_mpc.c",  # the MPC (codegen/mpc_binding.py: DAQP beside it)
                      "slosh_play.c")  # a stored plan played (codegen/play_binding.py)
# the trajectory generator and the reactive/shaped reference (runtime C, twins of slosh_toolkit.control.otg and slosh_toolkit.control.shaping)
REFERENCE_SOURCES = ("slosh_otg.c", "slosh_otg.h", "slosh_ref.c", "slosh_ref.h")


def copy_runtime(out: Path, names: tuple[str, ...]) -> list[Path]:
    """Copy runtime sources (``codegen/runtime``) beside the generated code."""
    files = []
    for n in names:
        dst = out / n
        dst.write_text((RUNTIME / n).read_text())
        files.append(dst)
    return files


def build_bench(gen: GeneratedController, sanitize: bool = False) -> Path:
    """The C-loop benchmark ``slosh_ctrl_bench`` (optionally with ASan and UBSan)."""
    from slosh_toolkit.codegen.build import compile_executable

    (src,) = copy_runtime(gen.folder, ("slosh_ctrl_bench.c",))
    flags = ("-fsanitize=address,undefined", "-fno-omit-frame-pointer", "-g") if sanitize else ()
    name = "slosh_ctrl_bench_san" if sanitize else "slosh_ctrl_bench"
    return compile_executable([src, *gen.sources], gen.folder, name, opt="-O1" if sanitize else "-O2",
                              extra_flags=flags)


def default_qcqp_config(robot):
    """The QCQP configuration a generation for ``robot`` records as its default: the thesis's
    task limits, the robot's joint limits and default acceleration limits
    (:data:`slosh_toolkit.robots.registry.ACCEL_DEFAULTS`; 10 rad/s^2 for a robot not built in)."""
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.robots.registry import ACCEL_DEFAULTS

    n = getattr(robot, "n_joints", 6)
    if getattr(robot, "name", "irb140") == "irb140" and n == 6:
        return QCQPConfig()
    return QCQPConfig(limits=robot.limits, qdd_max=ACCEL_DEFAULTS.get(getattr(robot, "name", ""), (10.0,) * n))


def generate_controller(out_dir: str | Path, robot=None, qcqp_cfg=None, params=None,
                        opts: SolverOptions = SolverOptions(), compile_: bool = True,
                        controller: str = "shaped", hil_target: bool = True) -> GeneratedController:
    """Run the pipeline into ``out_dir``; returns the generated (and built) controller.
    ``controller`` (``reactive`` or ``shaped``) is recorded in ``slosh_ctrl_config.h`` as the
    default of the reference generator ``slosh_ref`` (the step itself is the same)."""
    from slosh_toolkit.robots.irb140 import IRB140
    from slosh_toolkit.liquid.pendulum import SloshParams

    robot = robot or IRB140()
    qcqp_cfg = qcqp_cfg or default_qcqp_config(robot)
    params = params or SloshParams(22.65, 0.012)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c_cg, h_cg, emitted = emit_data(out, robot)
    c_api, h_api = write_solver(out, emitted[0], h_cg.name, opts, getattr(robot, "n_joints", 6))
    # the reference generators (reactive and shaped) ship in the library beside the step
    ref = [f for f in copy_runtime(out, REFERENCE_SOURCES) if f.suffix == ".c"]
    sources = [c_api, c_cg, *ref]
    copy_runtime(out, ("slosh_ctrl_bench.c",))
    exes = [{"name": "slosh_ctrl_bench", "sources": ["slosh_ctrl_bench.c"], "libs": ["m"]}]
    if hil_target:  # its sources are added beside by slosh_toolkit.codegen.hil.target.add_target
        exes.append({"name": "slosh-hil-target", "sources": list(HIL_TARGET_SOURCES),
                     "libs": ["${CMAKE_CURRENT_SOURCE_DIR}/libdaqp.so", "m"]})
    write_project(out, sources, qcqp_cfg.vector(), params.vector(), executables=exes, controller=controller)
    gen = GeneratedController(out, tuple(sources), h_api, functions=emitted, n_joints=getattr(robot, "n_joints", 6))
    return build(gen) if compile_ else gen


def cached_controller(robot=None) -> Path:
    """``libslosh_ctrl.so`` generated and built once per toolkit version and source, in the
    cache folder (:func:`slosh_toolkit.codegen.build.cache_root`). The configuration and parameters are
    run-time inputs, so one library serves every run."""
    from slosh_toolkit.codegen.build import cached_build

    gens = {}

    def generate(folder):
        gens[folder] = generate_controller(folder, robot, compile_=False)
        return [*gens[folder].sources, *sorted(Path(folder).glob("*.h"))]

    return cached_build("ctrl", generate, lambda folder: build(gens[folder]), "libslosh_ctrl.so")
