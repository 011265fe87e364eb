"""Nothing lost on a signal, no input overwritten through a file it names, no number inside a file
unbounded: every case is refused before any work with exit 2 and one line, changes nothing and
leaves nothing (docs/inputs.md); a signal rolls a run back and exits 128 + its number."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from clihelp import assert_bad_input, slosh
from slosh_toolkit.files.outputs import snapshot
from slosh_toolkit.robots.task import MAX_WAYPOINTS, shipped_task

TASK = shipped_task("ur5_pick_place").read_text()


@pytest.fixture
def ws(tmp_path, monkeypatch):
    """A folder with a params file, a task file naming it, a URDF-robot task, a path and specs."""
    monkeypatch.chdir(tmp_path)
    Path("mug.json").write_text(json.dumps({"wn": 22.65, "xi": 0.012, "source": "test"}))
    Path("t.toml").write_text(TASK.replace("radius = 0.033\nfill = 0.05", 'params = "mug.json"'))
    Path("arm.urdf").write_text("<robot name='arm'/>")
    Path("u.toml").write_text(TASK.replace('robot = "ur5"', 'robot = "arm.urdf"\nbase_link = "a"\ntip_link = "b"'))
    t = np.linspace(0.0, 1.0, 101)
    np.savetxt("path.csv", np.column_stack([t, 0.1 * t**2, 0 * t, 0 * t]), delimiter=",", header="t,x,y,z",
               comments="")
    Path("sim.toml").write_text('job = "simulate"\ntask = "t.toml"\n[axes]\nalpha_lim_deg = [10, 5]\n')
    Path("pred.toml").write_text('job = "predict"\npaths = ["path.csv"]\n[base]\nwn = 22.65\nxi = 0.01\n')
    Path("sub").mkdir()
    Path("sub/params.json").write_text(json.dumps({"wn": 22.65, "xi": 0.012}))
    return tmp_path


def refused(capsys, root: Path, argv: list, *fragments: str) -> None:
    before = snapshot(root)
    r = slosh(capsys, *argv)
    assert_bad_input(r, *fragments)
    assert snapshot(root) == before, "an input was touched or an output left behind"


# ------------------------------------------------------------------ 1. every file a run reads is an input
NAMED_INSIDE = [
    (["simulate", "--task", "t.toml", "--out", "mug.json"], "is the input 'mug.json' (named in 't.toml')"),
    (["hil", "--task", "t.toml", "--out", "mug.json"], "is the input 'mug.json'"),
    (["plan", "--task", "t.toml", "--out", "p.h5", "--export", "mug.json"], "is the input 'mug.json'"),
    (["plan", "--task", "u.toml", "--out", "arm.urdf"], "is the input 'arm.urdf'"),
    (["sweep", "sim.toml", "--out", "mug.json"], "mug.json' (named in 'sim.toml')"),
    (["sweep", "sim.toml", "--out", "t.toml"], "t.toml' (named in 'sim.toml')"),
    (["sweep", "pred.toml", "--out", "path.csv"], "path.csv' (named in 'pred.toml')"),
]


@pytest.mark.parametrize("argv, fragment", NAMED_INSIDE, ids=[" ".join(a[:2] + a[-2:]) for a, _ in NAMED_INSIDE])
def test_a_file_named_inside_an_input_is_an_input(capsys, ws, argv, fragment):
    refused(capsys, ws, argv, fragment)


FOLDER_HOLDS_INPUT = [
    (["codegen", "--out", "sub", "--params", "sub/params.json"], "--out 'sub' holds the input 'sub/params.json'"),
    (["codegen", "--out", ".", "--task", "t.toml"], "--out '.' holds the input 't.toml'"),
    (["simulate", "--scenario", "thesis-sim", "--alpha-lim", "10", "--params", "sub/fig.png", "--out", "a.h5",
      "--plot", "sub"], "--plot 'sub' holds the input 'sub/fig.png', a name (*.png) the command writes there"),
]


@pytest.mark.parametrize("argv, fragment", FOLDER_HOLDS_INPUT, ids=[" ".join(a[:1] + a[-2:]) for a, _ in FOLDER_HOLDS_INPUT])
def test_a_folder_output_may_not_hold_an_input_it_would_write(capsys, ws, argv, fragment):
    """A folder output may not hold an input under a name the command writes there (any name for
    codegen's folder; a figure's for --plot), refused before any work."""
    Path("sub/fig.png").write_bytes(b"\x89PNG not really")
    t0 = time.perf_counter()
    refused(capsys, ws, argv, fragment)
    assert time.perf_counter() - t0 < 20.0, "refused only after the run"


def test_figures_may_go_beside_the_inputs(capsys, ws):
    """--plot into the folder of the inputs is fine when no input has a figure's name."""
    r = slosh(capsys, "predict", "path.csv", "--params", "mug.json", "--out", "o.h5", "--plot", "p.png", "--json")
    assert r.code == 0, r.err
    r = slosh(capsys, "identify", "sub/params.json", "--plot", "sub")
    assert r.code == 2 and "holds the input" not in r.err  # refused for the log, not for the folder


# ------------------------------------------------------------------ 3. numbers inside files
def _path(name: str, times) -> str:
    rows = ["t,x,y,z"] + [f"{t!r},{0.001 * k},0,0" for k, t in enumerate(times)]
    Path(name).write_text("\n".join(rows) + "\n")
    return name


@pytest.mark.parametrize("times, fragment", [
    ([k * 1e-9 for k in range(100)], "median time step is 1e-09 s"),
    ([k * 1e-8 for k in range(100)], "median time step is 1e-08 s"),
    ([k * 1e-12 for k in range(100)], "median time step is 1e-12 s"),
    ([k * 1e-310 for k in range(100)], "median time step is 1e-310 s"),
    ([k * 5e-324 for k in range(100)], "median time step is 4.94e-324 s"),
], ids=["1e-9", "1e-8", "1e-12", "subnormal", "subnormal steps"])
def test_tiny_path_steps_are_refused_before_any_work(capsys, ws, times, fragment):
    _path("tiny.csv", times)
    refused(capsys, ws, ["predict", "tiny.csv", "--params", "mug.json", "--out", "o.h5"], fragment)


def test_the_samples_a_prediction_integrates_are_bounded(capsys, ws):
    _path("fine.csv", [k * 1e-5 for k in range(100)])
    refused(capsys, ws, ["predict", "fine.csv", "--params", "mug.json", "--out", "o.h5", "--settle", "600"],
            "the prediction would integrate", "more than")


def test_predict_is_exact_through_its_preallocated_buffers():
    """The prediction's arrays are allocated once for the path and the longest settling; the
    result equals the path integrated on its own, then the settling from its last state."""
    from slosh_toolkit.liquid.prediction import predict
    from slosh_toolkit.liquid.pendulum import SloshParams, rest_state, simulate_nonlinear

    t = np.arange(400) * 0.005
    pos = np.column_stack([0.2 * np.sin(3 * t), 0.1 * np.cos(2 * t), 0 * t])
    prm = SloshParams(22.65, 0.012)
    p = predict(t, pos, prm, settle=1.0)
    sub = p.settings["substeps"]
    assert p.t.size == 400 + 200 and np.all(np.diff(p.t) > 0) and np.all(p.acc[400:] == 0.0)
    path = simulate_nonlinear(t, p.acc[:400], prm, rest_state(), substeps=sub)
    free = simulate_nonlinear(p.t[399:], np.zeros((201, 3)), prm, path[-1], substeps=sub)
    np.testing.assert_array_equal(np.r_[path[:, 0], free[1:, 0]], p.theta)
    np.testing.assert_array_equal(np.r_[path[:, 2], free[1:, 2]], p.phi)


def _huge_int(digits: int) -> str:
    return "1" + "0" * (digits - 1)


@pytest.mark.parametrize("edit, fragment", [
    (lambda s: s.replace("dwell = 0.3", f"dwell = {_huge_int(5000)}"), "not TOML"),
    (lambda s: s.replace("dwell = 0.3", f"dwell = {_huge_int(4000)}"), "an integer of 4000 digits"),
    (lambda s: s.replace("alpha_lim_deg = 10", f"alpha_lim_deg = {_huge_int(400)}"), "an integer of 400 digits"),
    (lambda s: s.replace("[0.45, 0.20, 0.30]", f"[0.45, 0.20, {_huge_int(4000)}]"), "position must be finite"),
    (lambda s: s.replace('name = "ur5_pick_place"', f'name = "{"x" * 5000}"'), "at most 200 characters"),
    (lambda s: s + "\n[[waypoints]]\nq_deg = [0, -90, 90, -90, -90, 0]\n" * 3000, f"at most {MAX_WAYPOINTS}"),
], ids=["5000-digit", "4000-digit", "400-digit limit", "4000-digit position", "long name", "3000 waypoints"])
def test_numbers_and_sizes_inside_a_task_file_are_bounded(capsys, ws, edit, fragment):
    Path("bad.toml").write_text(edit(TASK))
    t0 = time.perf_counter()
    refused(capsys, ws, ["simulate", "--task", "bad.toml", "--out", "a.h5"], fragment)
    assert time.perf_counter() - t0 < 20.0, "refused only after the run"


@pytest.mark.parametrize("body, fragment", [
    (f'job = "simulate"\ntask = "thesis-sim"\n[axes]\nalpha_lim_deg = [{_huge_int(5000)}]\n', "not TOML"),
    (f'job = "simulate"\ntask = "thesis-sim"\n[axes]\nalpha_lim_deg = [{_huge_int(4000)}]\n',
     "an integer of 4000 digits"),
    (f'job = "simulate"\ntask = "thesis-sim"\n[base]\nseed = {_huge_int(300)}\n', "seed must be in"),
], ids=["5000-digit", "4000-digit", "300-digit seed"])
def test_numbers_inside_a_sweep_spec_are_bounded(capsys, ws, body, fragment):
    Path("bad.toml").write_text(body)
    refused(capsys, ws, ["sweep", "bad.toml", "--out", "r.parquet"], fragment)


@pytest.mark.parametrize("argv", [
    ["simulate", "--scenario", "thesis-sim", "--alpha-lim", "1_0", "--out", "a.h5"],
    ["simulate", "--scenario", "thesis-sim", "--alpha-lim", "\u0661\u0660", "--out", "a.h5"],
    ["constraint", "compare", "--samples", "1_000"],
    ["bench", "--instances", "\u0661\u0660\u0660\u0660"],
], ids=["underscore", "arabic-indic", "int underscore", "int arabic-indic"])
def test_numeric_options_take_the_numbers_the_files_take(capsys, ws, argv):
    refused(capsys, ws, argv, "not a number")


def test_a_subnormal_limit_gives_no_sloshing_mass(capsys, ws):
    refused(capsys, ws, ["params", "--radius", "0.033", "--fill", "0.05", "--alpha-lim", "1e-320"], "sloshing mass")


# ------------------------------------------------------------------ 2. signals roll back like exceptions
def _kill_self(sig):
    os.kill(os.getpid(), sig)
    time.sleep(1.0)  # the handler raises here, in the main thread


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("point", ["loop", "log", "figures"])
def test_a_signal_at_any_point_of_a_run_leaves_nothing(capsys, ws, monkeypatch, sig, code, point):
    """The signal arrives in the closed loop (the 100th step), while the log is being written
    (its temporary file complete, not yet renamed), or between the figures (the first written):
    exit 128 + its number, no output, no temporary file."""
    import slosh_toolkit.control.closed_loop as closed_loop
    import slosh_toolkit.files.logs as logs
    import slosh_toolkit.files.plotting as plotting

    calls = {"n": 0}
    if point == "loop":
        step = closed_loop.Plant.step

        def stepped(self, u):
            calls["n"] += 1
            if calls["n"] == 100:
                _kill_self(sig)
            return step(self, u)

        monkeypatch.setattr(closed_loop.Plant, "step", stepped)
    else:
        module = logs if point == "log" else plotting
        real = module.atomic_output

        def interrupted_output(path):
            import contextlib

            @contextlib.contextmanager
            def cm():
                with real(path) as tmp:
                    yield tmp
                    calls["n"] += 1
                    if point == "log" or calls["n"] == 2:
                        _kill_self(sig)
            return cm()

        monkeypatch.setattr(module, "atomic_output", interrupted_output)
    before = snapshot(ws)
    r = slosh(capsys, "simulate", "--scenario", "thesis-sim", "--alpha-lim", "15", "--solver", "piqp",
              "--out", "run.h5", "--plot", "figs")
    assert r.code == code, r.err
    assert f"interrupted by {signal.Signals(sig).name}" in r.err
    assert snapshot(ws) == before, "an output or a temporary file was left"
    assert calls["n"] >= 1


def _start(argv, cwd, ignore_sigint: bool):
    """``slosh ARGV`` as a process; with ``ignore_sigint`` it starts with SIGINT ignored, as a
    background job of a non-interactive shell does."""
    pre = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if ignore_sigint else None
    return subprocess.Popen([sys.executable, "-m", "slosh_toolkit.cli", *argv], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=pre)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_during_an_ipopt_solve_ends_the_run_promptly(tmp_path, sig):
    """The reactive controller never stops at 5 deg: the run is busy in ipopt's solves when the
    signal comes (CasADi turns the handler's exception into a failed solve). SIGINT is ignored
    at the start, as a background job's: the command installs its own handler."""
    argv = ["simulate", "--scenario", "thesis-sim", "--alpha-lim", "5", "--controller", "reactive", "--out", "a.h5",
            "--plot", "figs"]
    p = _start(argv, tmp_path, ignore_sigint=True)
    time.sleep(6.0)
    t0 = time.perf_counter()
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 128 + sig, err
    assert time.perf_counter() - t0 < 2.0, "not ended promptly"
    assert sorted(os.listdir(tmp_path)) == [], os.listdir(tmp_path)


def test_a_signal_stops_the_hil_target_and_prints_its_counters(tmp_path):
    # 5 deg: the shaped motion and its settling keep the target busy for about 4 s
    p = _start(["hil", "--scenario", "thesis-sim", "--alpha-lim", "5", "--out", "a.h5"], tmp_path,
               ignore_sigint=True)
    deadline = time.monotonic() + 180.0  # the first run builds the target
    while not _children(p.pid, "slosh-hil-target") and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.1)
    target = _children(p.pid, "slosh-hil-target")
    assert target, "the target did not start"
    time.sleep(0.3)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    line = next(ln for ln in err.splitlines() if ln.startswith("slosh-hil-target stopped: "))
    counters = json.loads(line.split(": ", 1)[1])
    assert counters["received"] > 0 and counters["sent"] > 0
    assert sorted(os.listdir(tmp_path)) == []
    assert not _children(p.pid, "slosh-hil-target") and not any(os.path.exists(f"/proc/{pid}") for pid in target)


def _children(ppid: int, name: str) -> list[int]:
    """The processes called ``name`` whose parent is ``ppid`` (Linux /proc: the parent's
    ``children`` lists where the kernel keeps them, else a scan of every process, which is slow
    on a host with many)."""
    listed = list(Path(f"/proc/{ppid}/task").glob("*/children"))
    if listed:
        pids = [int(c) for f in listed for c in _read(f).split()]
    else:
        pids = [int(d) for d in os.listdir("/proc") if d.isdigit()]
    found = []
    for pid in pids:
        stat = _read(Path(f"/proc/{pid}/stat"))
        if not stat:
            continue
        comm = stat[stat.index("(") + 1:stat.rindex(")")]
        if comm == name[:15] and int(stat[stat.rindex(")") + 2:].split()[1]) == ppid:
            found.append(pid)
    return found


def _read(path: Path) -> str:
    try:
        return path.read_text()
    except OSError:
        return ""


# ------------------------------------------------------------------ 5. a tilted path: its own model, never the upright one
def _tilted_path(name: str, tilt_deg: float) -> str:
    """A path whose container turns about x up to ``tilt_deg`` (columns t; x; y; z; qx; qy; qz; qw)."""
    t = np.linspace(0.0, 2.0, 401)
    b = np.radians(tilt_deg) * np.sin(np.pi * t / 2.0) ** 2
    rows = np.column_stack([t, 0.1 * t, 0 * t, 0 * t, np.sin(b / 2), 0 * t, 0 * t, np.cos(b / 2)])
    np.savetxt(name, rows, delimiter=";", header="t;x;y;z;qx;qy;qz;qw", comments="")
    return name


def test_identify_refuses_a_tilted_motion_not_taking_it_as_upright(capsys, ws):
    _tilted_path("tilt.csv", 5.0)
    refused(capsys, ws, ["identify", "path.csv", "--motion", "tilt.csv"], "tilts the container by 5 deg",
            "within 1 deg of upright")


@pytest.mark.parametrize("extra", [[], ["--model", "rotating", "--radius", "0.03", "--fill", "0.05"]],
                         ids=["predict", "predict rotating"])
def test_a_tilted_path_is_predicted_with_the_tilting_model_and_refused_beyond_its_domain(capsys, ws, extra):
    """Issue 33: slosh predict no longer ignores (nor refuses) a path's tilt; beyond 45 deg it refuses."""
    _tilted_path("tilt.csv", 5.0)
    r = slosh(capsys, "predict", "tilt.csv", "--params", "mug.json", "--out", "o.h5", "--json", *extra)
    assert r.code == 0, r.err
    d = r.json()
    assert d["tilt_used"] and d["max_tilt_deg"] == pytest.approx(5.0, abs=0.01)
    assert d["peak_alpha_deg"] >= 4.9  # the liquid stays level while the container leans: 5 deg from its axis
    _tilted_path("tilt.csv", 50.0)
    refused(capsys, ws, ["predict", "tilt.csv", "--params", "mug.json", "--out", "o.h5", *extra],
            "tilts the container by 50 deg", "within 45 deg of upright")


def test_a_path_within_a_degree_of_upright_is_predicted(capsys, ws):
    _tilted_path("tilt.csv", 0.5)
    r = slosh(capsys, "predict", "tilt.csv", "--params", "mug.json", "--out", "o.h5", "--json")
    assert r.code == 0, r.err
    assert np.isfinite(r.json()["peak_alpha"])
