"""The C-loop benchmark of the whole controller step (``codegen/runtime/slosh_step_bench.c``).

One step is what the controller does every cycle: task state, reference (``slosh_ref``: reactive
or shaped; ``slosh_mpc``: the MPC's), QCQP step (``slosh_ctrl_step``). The benchmark replays the joint states of a recorded
closed-loop run (:func:`slosh_toolkit.control.simulator.simulate`) in order, REPEAT times, and reports each
step's command, status and wall time (the minimum and the mean over the replays). The file
layouts are documented in the C file's header.

* :func:`write_step_input` - the input file from a run (its joint states and the pendulum
  deviation ``dp`` from the run's pendulum state);
* :func:`build_step_bench` - generate the controller and the HIL helpers
  (:func:`slosh_toolkit.codegen.hil.target.generate_target`) and compile the benchmark beside them;
* :func:`run_step_bench` - run it and read its output.
"""

from __future__ import annotations

import math
import struct
import subprocess
from pathlib import Path

import numpy as np

from slosh_toolkit.errors import ParameterError, SloshError
from slosh_toolkit.files.layouts import NP, NQ

__all__ = ["MAGIC_IN", "MAGIC_OUT", "BENCH", "write_step_input", "read_step_output", "build_step_bench",
           "run_step_bench", "StepBenchError"]

MAGIC_IN = b"SLST"
MAGIC_OUT = b"SLSO"
VERSION = 1
N_REC = 2 * NQ + NP  # q, qd, dp (slosh_step_bench.c's REC)
N_OUT = NQ + 5  # u, status, ref code, mode + 10 tail, ns_min, ns_mean (its OUT)
BENCH = "slosh_step_bench"
BENCH_SOURCES = ("slosh_step_bench.c", "slosh_ref.c", "slosh_ref.h")
CONTROLLER_CODES = {"reactive": 0, "shaped": 1, "mpc": 2}


class StepBenchError(SloshError):
    """The benchmark refused its input or failed."""


def write_step_input(path, sim_result, controller_cfg, params, x_target) -> Path:
    """Write the benchmark's input file for the run ``sim_result``.

    Parameters
    ----------
    path : path
        The file to write.
    sim_result : slosh_toolkit.control.simulator.SimResult
        A closed-loop run (its ``q``, ``qd`` and pendulum state ``p``).
    controller_cfg : slosh_toolkit.control.controller.ControllerConfig
        The controller (``qcqp.vector()``, ``controller``, ``phase_sync``, ``shaping``); its QCQP
        must run every command period (``hold == 1``: the benchmark times every record as a step).
    params : slosh_toolkit.liquid.pendulum.SloshParams
        The controller's liquid model.
    x_target : (4,) array
    """
    if controller_cfg.hold != 1:
        raise ParameterError("the step benchmark needs the QCQP every command period, got hold = "
                             f"{controller_cfg.hold}")
    if controller_cfg.controller not in CONTROLLER_CODES:
        raise ParameterError(f"unknown controller {controller_cfg.controller!r}")
    mpc = []
    qc = controller_cfg.qcqp
    if controller_cfg.controller == "mpc":  # the MPC's task boxes, configuration and model (as the controller's)
        from slosh_toolkit.control.mpc import MPCConfig, axis_problem
        from slosh_toolkit.control.mpc_controller import mpc_qcqp

        m = MPCConfig()
        qc = mpc_qcqp(qc, m)
        mpc = [m.c_vector(), axis_problem(params.wn, params.xi, params.L, m).c_model()]
    cfg = np.asarray(qc.vector(), float)
    target = np.asarray(x_target, float)
    if target.shape != (4,):
        raise ParameterError(f"the target must have 4 task coordinates, got shape {target.shape}")
    conf = np.concatenate([cfg, np.asarray(params.vector(), float), target,
                           [float(CONTROLLER_CODES[controller_cfg.controller]), float(bool(controller_cfg.phase_sync))],
                           np.asarray(controller_cfg.shaping.vector(), float), *mpc])
    if sim_result.p is None:
        raise ParameterError("the run has no pendulum state (SimResult.p): record it with slosh_toolkit.control.simulator.simulate")
    P = np.asarray(sim_result.p, float)
    dp = np.column_stack([P[:, 0] - math.pi / 2, P[:, 1:]])
    recs = np.hstack([np.asarray(sim_result.q, float), np.asarray(sim_result.qd, float), dp])
    path = Path(path)
    with path.open("wb") as f:
        f.write(MAGIC_IN + struct.pack("<IIII", VERSION, recs.shape[0], cfg.size, N_REC))
        f.write(conf.astype("<f8").tobytes())
        f.write(np.ascontiguousarray(recs).astype("<f8").tobytes())
    return path


def read_step_output(path) -> dict:
    """The benchmark's output file as arrays: ``u`` (N, 6), ``status`` (N,), ``ref_rc`` (N,),
    ``mode`` (N,) and ``tail`` (N,) after each step, ``ns`` (N,) the per-step minimum wall time
    over the replays [ns] and ``ns_mean`` (N,) the mean."""
    b = Path(path).read_bytes()
    if len(b) < 16 or b[:4] != MAGIC_OUT:
        raise StepBenchError(f"{path}: not a step benchmark output")
    version, count, n_out = struct.unpack("<III", b[4:16])
    if version != VERSION or n_out != N_OUT or len(b) != 16 + 8 * n_out * count:
        raise StepBenchError(f"{path}: unexpected layout (version {version}, {n_out} doubles, {len(b)} bytes)")
    a = np.frombuffer(b, dtype="<f8", offset=16).reshape(count, n_out).astype(float)
    mt = a[:, NQ + 2].astype(int)
    tail = (mt >= 9).astype(int)  # mode + 10 tail, mode in -1..1
    return {"u": a[:, :NQ].copy(), "status": a[:, NQ].astype(int), "ref_rc": a[:, NQ + 1].astype(int),
            "mode": mt - 10 * tail, "tail": tail, "ns": a[:, NQ + 3].copy(), "ns_mean": a[:, NQ + 4].copy()}


def build_step_bench(folder, robot=None) -> Path:
    """Generate the controller and the task-state Function into ``folder`` and compile
    ``slosh_step_bench`` there (strict C99, -O2); returns the executable."""
    from slosh_toolkit.codegen.build import compile_executable
    from slosh_toolkit.codegen.ctrl_generator import copy_runtime
    from slosh_toolkit.codegen.hil.target import generate_target

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    sources, _ = generate_target(folder, robot, compile_=False)
    copy_runtime(folder, BENCH_SOURCES)
    names = {Path(s).name for s in sources}
    srcs = [Path(s) for s in sources if Path(s).name != "slosh_hil_target.c"]
    srcs = [folder / "slosh_step_bench.c", *srcs]
    if "slosh_ref.c" not in names:  # slosh_toolkit.codegen.hil.target may copy it already
        srcs.append(folder / "slosh_ref.c")
    from slosh_toolkit.codegen.mpc_binding import DAQP_LINK

    return compile_executable(srcs, folder, BENCH, opt="-O2", libs=(*DAQP_LINK, "-lm"))


def run_step_bench(exe, input, repeat: int = 1, output=None, timeout: float = 600.0) -> dict:
    """Run the benchmark on ``input`` (:func:`write_step_input`) ``repeat`` times; returns
    :func:`read_step_output`'s arrays."""
    input = Path(input)
    output = Path(output) if output is not None else input.with_name(input.stem + ".out.bin")
    p = subprocess.run([str(exe), str(input), str(output), str(int(repeat))], capture_output=True, text=True,
                       timeout=timeout)
    if p.returncode != 0:
        raise StepBenchError(f"{exe} exited with {p.returncode}: {p.stderr.strip() or p.stdout.strip()}")
    return read_step_output(output)
