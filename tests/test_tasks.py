"""Task files: checked fields with one-line reasons, inverse kinematics of position waypoints,
the closed loop through the waypoints (stops within 1 mm, the liquid within the limit), the
thesis motions as shipped task files, and the log's task attributes."""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

from clihelp import assert_bad_input, slosh
from slosh_toolkit.errors import InputError
from slosh_toolkit.control.simulator import SimConfig, simulate
from slosh_toolkit.robots.task import load_task, shipped_task

UR5 = shipped_task("ur5_pick_place")
GOOD = UR5.read_text()


def _write(tmp_path, text, name="t.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.replace('robot = "ur5"', 'robot = "kuka"'), "not a built-in robot"),
    (lambda s: s.replace('robot = "ur5"', 'robot = "arm.urdf"'), "needs base_link and tip_link"),
    (lambda s: s.replace("q_deg = [0, -90, 90, -90, -90, 0]", "q_deg = [0, -90, 90, -90, -90]"),
     "q_deg has 5 entries, the robot has 6 joints"),
    (lambda s: s.replace("radius = 0.033", "radius = -0.033"), "radius must lie in"),
    (lambda s: s.replace("acceleration = [5, 5, 5, 5, 5, 5]", "acceleration = [5, 5, 0, 5, 5, 5]"),
     "acceleration must be finite and > 0"),
    (lambda s: s.replace("acceleration = [5, 5, 5, 5, 5, 5]", "acceleration = [5, 5, 5]"),
     "acceleration has 3 entries"),
    (lambda s: s[:s.index("[[waypoints]]")], "waypoints must list at least two"),
    (lambda s: s.replace("alpha_lim_deg = 10", "alpha_lim_deg = -3"), "alpha_lim_deg must lie in"),
    (lambda s: s.replace("alpha_lim_deg = 10", "alpha_lim = 10"), "unknown field 'alpha_lim'"),
    (lambda s: s.replace("tool_rpy_deg = [180, 0, 0]", "tool_rpy_deg = [0, 0, 0]"), "not upright"),
    (lambda s: s.replace("position = [0.30, -0.35, 0.25]", "position = [3.0, 0.0, 0.25]"), "waypoint 3: position"),
    (lambda s: s.replace('controller = "shaped"', 'controller = "fast"'), "controller must be one of"),
    (lambda s: s.replace("dwell = 0.3", "dwell = -1"), "waypoint 2: dwell must lie in"),
    (lambda s: s + "\n[[waypoints]]\nq_deg = [0, 0, 0, 0, 0, 0]\nposition = [0.3, 0.0, 0.3]\n",
     "either q_deg or position"),
    (lambda s: s.replace("[container]", "[cup]"), "unknown field 'cup'"),
    (lambda s: "robot = ", "not TOML"),
    (lambda s: s.replace("tool_xyz = [0.0, 0.0, 0.10]", "tool_xyz = [0.0, 0.0, 1e300]"), "tool_xyz must lie within"),
    (lambda s: s.replace("acceleration = [5, 5, 5, 5, 5, 5]", "acceleration = [5, 5, 5, 5, 5, 1e308]"),
     "acceleration must lie within"),
    (lambda s: s.replace("position = [0.30, -0.35, 0.25]", "position = [1e300, 0, 0]"), "position must lie within"),
    (lambda s: s.replace("q_deg = [0, -90, 90, -90, -90, 0]", "q_deg = [0, -90, 0, -90, -90, 0]"), "singular"),
])
def test_bad_task_files_name_the_field(tmp_path, edit, match):
    p = _write(tmp_path, edit(GOOD))
    with pytest.raises(InputError, match=match):
        load_task(p).joint_waypoints()


def test_bad_task_file_exits_2_with_one_line(capsys, tmp_path):
    p = _write(tmp_path, GOOD.replace("radius = 0.033", "radius = -0.033"))
    r = slosh(capsys, "simulate", "--task", p, "--out", tmp_path / "o.h5")
    assert_bad_input(r, "radius")
    assert not (tmp_path / "o.h5").exists()


def test_position_waypoints_by_inverse_kinematics():
    task = load_task(UR5)
    robot = task.robot_model()
    Q = task.joint_waypoints()
    for w, q in zip(task.waypoints, Q):
        x = robot.fk_np(q)
        assert robot.limits.contains(q)
        assert abs(x[4] - math.pi / 2) < 1e-8 and abs(math.sin(x[5])) < 1e-8 and math.cos(x[5]) < 0  # upright
        if w.position is not None:
            np.testing.assert_allclose(x[:3], w.position, atol=1e-9)
    # nearest to the previous configuration: a small joint motion for a 10 cm move
    assert np.max(np.abs(Q[1] - Q[0])) < math.radians(20)


@pytest.fixture(scope="module")
def ur5_run():
    return simulate(SimConfig.for_task(UR5))


def test_ur5_task_stops_at_every_waypoint_within_the_limit(ur5_run):
    res = ur5_run
    times, pos = res.attrs["waypoint_times"], res.attrs["waypoint_positions"]
    assert np.all(np.isfinite(times)) and np.all(np.diff(times) > 0)
    for tk, p in zip(times, pos):
        i = int(np.searchsorted(res.t, tk - 1e-9))
        assert np.linalg.norm(res.x[i, :3] - p) <= 1e-3
    assert np.degrees(np.max(res.alpha)) <= 10 + 0.25
    assert res.summary()["stopped"] and res.summary()["final_error"] <= 1e-3


def test_one_arrival_rule_for_the_simulator_and_the_hil_session(ur5_run):
    """arrival_times (what `slosh hil --task` reports) on the simulator's own log gives the
    simulator's arrivals: the start of the stay within 1 mm that lasts the dwell."""
    from slosh_toolkit.robots.task import load_task
    from slosh_toolkit.control.task_run import arrival_times

    res = ur5_run
    dwells = [w.dwell for w in load_task(UR5).waypoints]
    got = arrival_times(res.t, res.x, res.attrs["waypoint_positions"], dwells)
    np.testing.assert_allclose(got, res.attrs["waypoint_times"], atol=1e-9)


def test_arrival_is_the_start_of_the_stay_not_the_first_touch():
    from slosh_toolkit.control.task_run import arrival_times

    t = np.arange(10) * 0.1
    x = np.zeros((10, 6))
    x[:, 0] = [0, 1, 1, 0.5, 1, 1, 1, 1, 1, 1]  # touches 1 at 0.1 s, leaves, stays from 0.4 s
    got = arrival_times(t, x, np.array([[0, 0, 0], [1, 0, 0]]))
    assert got.tolist() == [0.0, pytest.approx(0.4)]
    x[-1, 0] = 0.0  # it leaves at the end: not reached
    assert np.isnan(arrival_times(t, x, np.array([[0, 0, 0], [1, 0, 0]]))[1])
    x[:, 0] = [0, 1, 1, 0.5, 1, 1, 1, 0.2, 2, 2]  # a middle waypoint with a 0.3 s dwell, then another
    got = arrival_times(t, x, np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]]), dwells=[0, 0.3, 0])
    assert got.tolist() == [0.0, pytest.approx(0.4), pytest.approx(0.8)]


def test_task_log_attributes(ur5_run, tmp_path):
    path = tmp_path / "ur5.h5"
    ur5_run.write(path)
    with h5py.File(path) as f:
        assert f.attrs["robot"] == "ur5" and f.attrs["task"] == "ur5_pick_place"
        assert f.attrs["tool"].shape == (4, 4) and f["q"].shape[1] == 6
        assert f.attrs["waypoint_positions"].shape == (3, 3) and f.attrs["waypoint_times"].shape == (3,)


def test_thesis_task_file_is_the_scenario():
    a = simulate(SimConfig(scenario="thesis-sim", alpha_lim=math.radians(10)))
    b = simulate(SimConfig.for_task(shipped_task("thesis-sim"), alpha_lim=math.radians(10)))
    assert np.array_equal(a.q, b.q) and np.array_equal(a.alpha, b.alpha)


def test_simulate_task_cli(capsys, tmp_path):
    r = slosh(capsys, "simulate", "--task", UR5, "--alpha-lim", "inf", "--out", tmp_path / "o.h5", "--json")
    assert r.code == 0, r.err
    d = r.json()
    assert d["task"] == "ur5_pick_place" and d["robot"] == "ur5" and str(d["alpha_lim"]) == "inf"
    r = slosh(capsys, "simulate", "--scenario", "thesis-sim", "--out", tmp_path / "o2.h5")
    assert_bad_input(r, "--alpha-lim is required")
    r = slosh(capsys, "simulate", "--scenario", "thesis-sim", "--task", UR5, "--alpha-lim", "10",
              "--out", tmp_path / "o3.h5")
    assert r.code == 2


def test_codegen_task_builds_the_panda_controller(capsys, tmp_path):
    """The 7-joint Panda's generated C: dimensions from the robot, and its step equals the Python
    controller's closed loop to 1e-6 rad (slosh simulate --solver c)."""
    r = slosh(capsys, "codegen", "--task", shipped_task("panda_pick_place"), "--out", tmp_path / "c", "--no-build",
              "--json")
    assert r.code == 0, r.err
    d = r.json()
    assert d["robot"] == "panda" and d["n_joints"] == 7
    assert "#define SLOSH_CTRL_NQ 7" in (tmp_path / "c" / "slosh_ctrl.h").read_text()
    assert "slosh-hil-target" not in (tmp_path / "c" / "CMakeLists.txt").read_text()


@pytest.mark.slow  # over 15 s: the default run stays near 10 minutes; CI runs the slow ones too
@pytest.mark.parametrize("name", ["ur5_pick_place", "panda_pick_place"])
def test_c_solver_gives_the_python_joints(name):
    from slosh_toolkit.codegen.c_solver import c_controller_factory

    a = simulate(SimConfig.for_task(shipped_task(name)))
    b = simulate(SimConfig.for_task(shipped_task(name), solver="c"), controller_factory=c_controller_factory())
    assert a.q.shape == b.q.shape
    assert float(np.max(np.abs(a.q - b.q))) <= 1e-6


def test_panda_task_stops_at_every_waypoint_within_the_limit():
    res = simulate(SimConfig.for_task(shipped_task("panda_pick_place")))
    assert res.q.shape[1] == 7
    for tk, p in zip(res.attrs["waypoint_times"], res.attrs["waypoint_positions"]):
        i = int(np.searchsorted(res.t, tk - 1e-9))
        assert np.linalg.norm(res.x[i, :3] - p) <= 1e-3
    assert np.degrees(np.max(res.alpha)) <= 7 + 0.25 and res.summary()["stopped"]


@pytest.mark.slow  # over 15 s: the default run stays near 10 minutes; CI runs the slow ones too
def test_bench_task(capsys):
    r = slosh(capsys, "bench", "--task", UR5, "--instances", "300", "--skip", "ipopt", "clarabel", "piqp_fallback",
              "qocogen", "--json")
    assert r.code == 0, r.err
    d = r.json()
    assert d["instances"] == 300 and d["solvers"]["generated_c"]["failures"] == 0
    assert "step" not in d


@pytest.mark.parametrize("name", ["ur5_pick_place", pytest.param("panda_pick_place", marks=pytest.mark.slow)])
def test_hil_task_stops_at_every_waypoint(capsys, tmp_path, name):
    """slosh hil --task: the target (generated for the robot) switches to each next waypoint
    itself; the plant stops within 1 mm of each, the liquid within the limit, no deadline miss (in
    lockstep: a loaded machine's misses are not the task's, docs/hil.md)."""
    out = tmp_path / "hil.h5"
    r = slosh(capsys, "hil", "--task", shipped_task(name), "--lockstep", "--out", out, "--json")
    assert r.code == 0, r.err
    d = r.json()
    assert d["stopped"] and d["within_limit"] and d["lost_packets"] == 0 and d["deadline_misses"] == 0
    assert d["config"]["lockstep"] is True
    with h5py.File(out) as f:
        times, pos, x, t = f.attrs["waypoint_times"], f.attrs["waypoint_positions"], f["x"][:], f["t"][:]
        assert f["q"].shape[1] == load_task(shipped_task(name)).robot_model().n_joints
    assert np.all(np.isfinite(times))
    for tk, p in zip(times, pos):
        assert np.linalg.norm(x[int(np.searchsorted(t, tk - 1e-9)), :3] - p) <= 1e-3


def test_hil_target_refuses_bad_waypoint_lines(tmp_path):
    from slosh_toolkit.codegen.hil.target import TargetConfig, cached_target
    import subprocess

    exe = cached_target()
    good = (tmp_path / "ok.conf")
    from slosh_toolkit.codegen.hil.target import scenario_config, write_config
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.robots.scenarios import get_container

    write_config(good, scenario_config("thesis-sim", QCQPConfig(), get_container("mug").params()))
    bad = tmp_path / "bad.conf"
    bad.write_text(good.read_text() + "waypoint 0.4 0.1 0.3 0.0\n")  # four numbers: the wait is missing
    p = subprocess.run([str(exe), "--config", str(bad), "--port", "0"], capture_output=True,
                       text=True, timeout=30)
    assert p.returncode == 2 and "bad value of waypoint" in p.stderr
    with pytest.raises(InputError, match="waypoints"):
        TargetConfig(cfg=QCQPConfig().vector(), prm=np.array([22.65, 0.012, 9.81]), target=np.zeros(4),
                     waypoints=np.zeros((2, 4)))


@pytest.mark.slow  # over 15 s: the default run stays near 10 minutes; CI runs the slow ones too
def test_urdf_path_and_ur10_tasks(tmp_path):
    """A task whose robot is a URDF path (with base_link, tip_link and its own accelerations), and
    the built-in UR10: both run, stop at every waypoint and give the C solver's joints."""
    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.robots.registry import BUILTIN, example_robot_data

    urdf = example_robot_data() / BUILTIN["ur5"].urdf
    path_task = _write(tmp_path, GOOD.replace('robot = "ur5"', f'robot = "{urdf}"\nbase_link = "base_link"\n'
                                              'tip_link = "tool0"'), "path.toml")
    ur10 = _write(tmp_path, GOOD.replace('robot = "ur5"', 'robot = "ur10"'), "ur10.toml")
    for p in (path_task, ur10):
        a = simulate(SimConfig.for_task(p))
        b = simulate(SimConfig.for_task(p, solver="c"), controller_factory=c_controller_factory())
        assert a.summary()["stopped"] and np.all(np.isfinite(a.attrs["waypoint_times"]))
        assert a.q.shape == b.q.shape and float(np.max(np.abs(a.q - b.q))) <= 1e-6
    assert load_task(path_task).robot_model().n_joints == 6


def test_special_files_as_task_exit_2_without_reading(capsys, tmp_path):
    """A device, a FIFO, a directory or a huge file given as the task (or the URDF) is refused
    before it is read: exit 2 with a reason, never a hang."""
    import os

    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (2 << 20))
    for p, why in (("/dev/zero", "not a regular file"), (fifo, "not a regular file"), (tmp_path, "directory"),
                   (big, "too large")):
        r = slosh(capsys, "simulate", "--task", p, "--out", tmp_path / "o.h5")
        assert_bad_input(r, why)
    urdf_fifo = tmp_path / "arm.urdf"
    os.mkfifo(urdf_fifo)
    t = _write(tmp_path, GOOD.replace('robot = "ur5"', f'robot = "{urdf_fifo}"\nbase_link = "a"\ntip_link = "b"'))
    r = slosh(capsys, "simulate", "--task", t, "--out", tmp_path / "o.h5")
    assert_bad_input(r, "URDF")


def test_t_max_limits_each_leg():
    """SimConfig's t_max (slosh simulate --t-max) bounds each leg: a leg cut short leaves its
    waypoint and the later ones unreached (NaN)."""
    res = simulate(SimConfig.for_task(UR5, t_max=0.3))
    assert res.t[-1] <= 0.3 + 1e-9 and not res.summary()["stopped"]
    assert np.isnan(res.attrs["waypoint_times"][1:]).all()
