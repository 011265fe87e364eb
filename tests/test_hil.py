"""slosh-hil-target and slosh hil: the target's answers, its fault logic (garbage, absurd
numbers, order, sequence jumps, foreign senders, keys, extrapolation, the spill-safe stop,
signals, its parent's death), standalone use from 'slosh codegen', and short end-to-end runs.

Timing is never asserted (deadline misses depend on the machine's load); the tests check what
the target computes and counts."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest

from slosh_toolkit.codegen.hil import packets as pk

TS = 0.004


def make_config(tmp_path, scenario, alpha_deg=10.0, **kw):
    from slosh_toolkit.codegen.hil.target import TargetConfig, write_config
    from slosh_toolkit.control.qcqp import QCQPConfig

    _, params, x_target = scenario
    qc = QCQPConfig(Ts=TS, alpha_lim=math.radians(alpha_deg))
    return write_config(tmp_path / "target.conf", TargetConfig(qc.vector(), params.vector(), x_target, **kw))


class Harness:
    """A hand-driven plant: a UDP socket to a running target (``proc``, or :meth:`connect` later)."""

    def __init__(self, proc=None, key=None):
        self.key = key
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        host, port = self.sock.getsockname()
        self.address = f"{host}:{port}"  # ADDR:PORT
        if proc is not None:
            self.connect(proc)

    def connect(self, proc):
        self.sock.connect(proc.address)

    def send_state(self, seq, q, qd, dp, flags=pk.LIQUID_STATE, key="same"):
        key = self.key if key == "same" else key
        self.sock.send(pk.encode_state(pk.State(seq, int(seq * TS * 1e9), q, qd, dp, flags), key))

    def recv(self, timeout=0.5):
        self.sock.settimeout(timeout)
        try:
            cmd, code = pk.decode_command(self.sock.recv(1024), self.key)
        except socket.timeout:
            return None
        assert code == 0, pk.REASONS[code]
        assert np.all(np.isfinite(cmd.q_ref)) and np.all(np.isfinite(cmd.qd_ref)) and np.all(np.isfinite(cmd.u))
        return cmd

    def recv_seq(self, seq, fresh=True, timeout=2.0, limit=1000):
        """The command of cycle ``seq`` (fresh: not extrapolated), skipping the others."""
        for _ in range(limit):
            cmd = self.recv(timeout)
            assert cmd is not None, f"no command for cycle {seq}"
            if cmd.seq == seq and not (fresh and cmd.extrapolated):
                return cmd
        raise AssertionError(f"no command for cycle {seq} among {limit}")

    def close(self):
        self.sock.close()


def test_target_answers_like_the_python_controller(target_exe, tmp_path, scenario, robot):
    """One state -> one command: the generated step with the C OTG equals the Python controller
    (ruckig OTG + the same generated step) to the OTG's tolerance. These random states tilt the
    container; where no command within the limits follows the orientation law (status 3 or 4) the
    target tries the step with the law eased, as :func:`eased_step` says."""
    from slosh_toolkit.codegen.c_solver import c_solver
    from slosh_toolkit.codegen.ctrl_binding import CController
    from slosh_toolkit.codegen.hil.target import TargetProcess, eased_configs, eased_step
    from slosh_toolkit.control.controller import ControllerConfig, ReactiveController
    from slosh_toolkit.control.qcqp import QCQPConfig

    sc, params, x_target = scenario
    rng = np.random.default_rng(11)
    qc = QCQPConfig(Ts=TS, alpha_lim=math.radians(10))
    ctrl = ReactiveController(robot, params, ControllerConfig(qcqp=qc, solver="c"), x_target, c_solver)
    eased = [CController(ctrl.primary.path, c, params.vector()) for c in eased_configs(qc.vector())]
    n_eased = 0
    with TargetProcess(target_exe, make_config(tmp_path, scenario, grace_us=1e5)) as proc:
        h = Harness(proc)
        for seq in range(20):
            q = sc.q0_array() + rng.normal(scale=0.05, size=6)
            qd = rng.normal(scale=0.2, size=6)
            dp = rng.normal(scale=[0.05, 0.5, 0.05, 0.5])
            h.send_state(seq, q, qd, dp)
            cmd = h.recv()
            assert cmd is not None and cmd.seq == seq and not cmd.extrapolated
            ref = ctrl.step(q, qd, dp)
            u, status = eased_step((ref.u, ref.status),
                                   (e.step(q, qd, dp, ref.xref, ref.xdref)[::2] for e in eased))
            n_eased += status != ref.status
            assert cmd.status == status
            np.testing.assert_allclose(cmd.u, u, rtol=0, atol=1e-6)
            np.testing.assert_array_equal(cmd.q_ref, q + TS * qd + 0.5 * TS * TS * cmd.u)
            np.testing.assert_array_equal(cmd.qd_ref, qd + TS * cmd.u)
            assert cmd.compute_ns > 0
        h.close()
    assert proc.returncode == 0
    assert proc.counters["accepted"] == 20 and proc.counters["malformed"] == 0
    assert proc.counters["eased"] == n_eased > 0


def test_garbage_is_counted_and_ignored(target_exe, tmp_path, scenario):
    from slosh_toolkit.codegen.hil.target import TargetProcess

    sc, _, _ = scenario
    rng = np.random.default_rng(12)
    good = pk.encode_state(pk.State(0, 0, sc.q0_array(), np.zeros(6), np.zeros(4)))
    bad_crc = bytearray(good)
    bad_crc[40] ^= 0x10
    nan = pk.encode_state(pk.State(0, 0, np.full(6, np.nan), np.zeros(6), np.zeros(4)))
    absurd = pk.encode_state(pk.State(0, 0, np.full(6, 1.797e308), np.full(6, 1.797e308), np.zeros(4)))
    keyed = pk.encode_state(pk.State(0, 0, sc.q0_array(), np.zeros(6), np.zeros(4)), b"k" * 16)
    garbage = [b"", b"x", rng.integers(0, 256, 156, dtype=np.uint8).tobytes(), good[:-3], bytes(bad_crc), nan,
               b"XLSH" + good[4:], pk.encode_command(pk.Command(0, 0, np.zeros(6), np.zeros(6), np.zeros(6), 0, 0, 0)),
               absurd, keyed]
    with TargetProcess(target_exe, make_config(tmp_path, scenario)) as proc:
        h = Harness(proc)
        for g in garbage:
            h.sock.send(g)
        assert h.recv(timeout=0.05) is None  # no answer to garbage
        h.sock.send(good)  # and it still works
        cmd = h.recv()
        assert cmd is not None and cmd.seq == 0
        h.close()
    c = proc.counters
    assert proc.returncode == 0
    assert c["received"] == len(garbage) + 1 and c["malformed"] == len(garbage) and c["accepted"] == 1
    assert c["malformed_by"] == {"length": 3, "magic": 2, "version": 0, "type": 1, "checksum": 1, "value": 1,
                                 "range": 1, "keying": 1, "auth": 0}
    assert c["foreign"] == 0 and c["keyed"] is False and c["peer"] == h.address


def test_absurd_state_is_rejected_and_no_command_is_ever_non_finite(target_exe, tmp_path, scenario):
    """The issue's packet (finite, absurd: q = qd = 1.797e308) is rejected as range and gets no
    answer; every number of every later command, the predicted ones included, is finite."""
    from slosh_toolkit.codegen.hil.target import TargetProcess

    sc, _, _ = scenario
    with TargetProcess(target_exe, make_config(tmp_path, scenario, grace_us=0, stop_after=5)) as proc:
        h = Harness(proc)
        h.send_state(0, np.full(6, 1.797e308), np.full(6, 1.797e308), np.zeros(4))
        h.send_state(1, np.full(6, 12.0), np.full(6, 30.0), np.array([3.0, 300.0, -3.0, -300.0]))  # at the bounds
        first = h.recv_seq(1)
        cmds = [h.recv() for _ in range(20)]  # predicted: the state stopped coming
        h.close()
    assert first.status in (0, 2, 3, 4)
    assert all(c is not None and c.extrapolated for c in cmds) and cmds[-1].stopping
    c = proc.counters
    assert c["malformed_by"]["range"] == 1 and c["accepted"] == 1 and c["guarded"] == 0


def test_order_stale_lost_and_extrapolation(target_exe, tmp_path, scenario):
    """Out-of-order and duplicate packets are ignored; a missing state is answered from the
    prediction; its late packet is then stale; gaps count as lost."""
    from slosh_toolkit.codegen.hil.target import TargetProcess

    sc, _, _ = scenario
    q, qd, dp = sc.q0_array(), np.zeros(6), np.zeros(4)
    with TargetProcess(target_exe, make_config(tmp_path, scenario, grace_us=20000)) as proc:
        h = Harness(proc)
        h.send_state(5, q, qd, dp)
        c5 = h.recv()
        assert c5.seq == 5 and not c5.extrapolated
        h.send_state(3, q, qd, dp)  # older: out of order
        h.send_state(5, q, qd, dp)  # duplicate: out of order
        c6 = h.recv(timeout=0.5)  # nothing for cycle 6: answered from the prediction after Ts + grace
        assert c6 is not None and c6.seq == 6 and c6.extrapolated and not c6.stopping
        # the prediction is the state the command of cycle 5 leads to
        np.testing.assert_allclose(c6.q_ref, c5.q_ref + TS * c5.qd_ref + 0.5 * TS * TS * c6.u, rtol=0, atol=1e-15)
        h.send_state(6, q, qd, dp)  # cycle 6 was answered: stale
        h.send_state(8, c6.q_ref, c6.qd_ref, dp)  # cycle 7 never sent: lost
        # cycle 7 is answered from the prediction 4 ms after cycle 6 was; on a loaded machine that
        # may come before state 8 arrives, so skip it
        c8 = h.recv_seq(8)
        assert c8.seq == 8 and not c8.extrapolated
        h.close()
    c = proc.counters
    assert (c["out_of_order"], c["stale"], c["lost"], c["accepted"]) == (2, 1, 1, 2)
    assert c["extrapolated"] >= 1 and c["malformed"] == 0


def test_sequence_jump_resynchronises(target_exe, tmp_path, scenario):
    """seq = 0xFFFFFFFF (valid, accepted) does not lock the plant out: its next packets are out
    of order, and the third with consecutive numbers resynchronises; so do a restarted plant
    (back to 0) and the wrap-around."""
    from slosh_toolkit.codegen.hil.target import TargetProcess

    sc, _, _ = scenario
    q, qd, dp = sc.q0_array(), np.zeros(6), np.zeros(4)
    with TargetProcess(target_exe, make_config(tmp_path, scenario, grace_us=1e6)) as proc:
        h = Harness(proc)
        for k in range(5):
            h.send_state(k, q, qd, dp)
            h.recv_seq(k)
        h.send_state(0xFFFFFFFF, q, qd, dp)  # one valid packet from the future
        h.recv_seq(0xFFFFFFFF)
        for k in (5, 6, 7):  # 5 and 6 are out of order; 7 resynchronises
            h.send_state(k, q, qd, dp)
        assert h.recv_seq(7).seq == 7
        h.send_state(8, q, qd, dp)
        h.recv_seq(8)
        for k in (0, 1, 2, 3):  # the plant restarts
            h.send_state(k, q, qd, dp)
        h.recv_seq(2)
        h.recv_seq(3)
        for k in (0xFFFFFFFE, 0xFFFFFFFF, 0, 1, 2):  # a jump ahead, then the wrap-around
            h.send_state(k, q, qd, dp)
        h.recv_seq(0xFFFFFFFF)
        h.recv_seq(2)
        h.close()
    c = proc.counters
    assert c["seq_resyncs"] == 3 and c["out_of_order"] == 6
    assert c["received"] == c["accepted"] + c["out_of_order"] + c["stale"] + c["malformed"] + c["foreign"]


def test_a_plant_behind_the_prediction_resynchronises(target_exe, tmp_path, scenario):
    """States that keep arriving after their cycle was answered from the prediction (stale) do not
    leave the target answering blind: three consecutive ones resynchronise."""
    from slosh_toolkit.codegen.hil.target import TargetProcess

    sc, _, _ = scenario
    q, qd, dp = sc.q0_array(), np.zeros(6), np.zeros(4)
    with TargetProcess(target_exe, make_config(tmp_path, scenario, grace_us=0, stop_after=1000)) as proc:
        h = Harness(proc)
        h.send_state(0, q, qd, dp)
        h.recv_seq(0)
        h.recv_seq(4, fresh=False)  # cycles 1..4 answered from the prediction
        for k in (1, 2, 3):
            h.send_state(k, q, qd, dp)
        assert not h.recv_seq(3).extrapolated  # the third resynchronised: answered from its state
        h.close()
    c = proc.counters
    assert c["seq_resyncs"] >= 1 and c["stale"] >= 2 and c["accepted"] >= 2


def test_the_session_belongs_to_its_first_sender(target_exe, tmp_path, scenario):
    """A valid packet from another port is counted as foreign and ignored: the commands keep
    going to the first sender."""
    from slosh_toolkit.codegen.hil.target import TargetProcess

    sc, _, _ = scenario
    q, qd, dp = sc.q0_array(), np.zeros(6), np.zeros(4)
    with TargetProcess(target_exe, make_config(tmp_path, scenario, grace_us=1e6)) as proc:
        a, b = Harness(proc), Harness(proc)
        a.send_state(0, q, qd, dp)
        a.recv_seq(0)
        b.send_state(1, q + 0.1, qd, dp)  # the intruder
        assert b.recv(timeout=0.05) is None
        a.send_state(1, q, qd, dp)
        c1 = a.recv_seq(1)
        np.testing.assert_array_equal(c1.q_ref, q + 0.5 * TS * TS * c1.u)  # from a's state, not b's
        a.close()
        b.close()
    c = proc.counters
    assert c["foreign"] == 1 and c["accepted"] == 2 and c["peer"] == a.address


def test_peer_option_binds_the_session(target_exe, tmp_path, scenario):
    from slosh_toolkit.codegen.hil.target import TargetProcess

    sc, _, _ = scenario
    q, qd, dp = sc.q0_array(), np.zeros(6), np.zeros(4)
    a, b = Harness(), Harness()
    with TargetProcess(target_exe, make_config(tmp_path, scenario, grace_us=1e6), peer=a.address) as proc:
        a.connect(proc)
        b.connect(proc)
        b.send_state(0, q, qd, dp)  # first, but not the peer
        assert b.recv(timeout=0.05) is None
        a.send_state(0, q, qd, dp)
        a.recv_seq(0)
    a.close()
    b.close()
    c = proc.counters
    assert c["foreign"] == 1 and c["accepted"] == 1 and c["malformed"] == 0


def test_keyed_session(target_exe, tmp_path, scenario):
    """--key-file: keyed states get keyed commands; unkeyed packets (keying) and packets keyed
    with another key (auth) are rejected."""
    from slosh_toolkit.codegen.hil.target import TargetProcess

    sc, _, _ = scenario
    key = bytes(range(100, 132))
    (tmp_path / "key").write_bytes(key)
    q, qd, dp = sc.q0_array(), np.zeros(6), np.zeros(4)
    with TargetProcess(target_exe, make_config(tmp_path, scenario, grace_us=1e6), key_file=tmp_path / "key") as proc:
        h = Harness(proc, key=key)
        h.send_state(0, q, qd, dp, key=None)
        h.send_state(0, q, qd, dp, key=b"another key, 21")
        h.send_state(0, q, qd, dp)
        c0 = h.recv_seq(0)
        h.sock.settimeout(1.0)
        h.send_state(1, q, qd, dp)
        raw = h.sock.recv(1024)
        assert len(raw) == pk.COMMAND_BYTES + pk.TAG_BYTES and pk.decode_command(raw)[1] == 8  # keyed
        assert pk.decode_command(raw, key)[0].seq == 1 and c0.seq == 0
        h.close()
    c = proc.counters
    assert c["keyed"] is True and c["accepted"] == 2
    assert c["malformed_by"]["keying"] == 1 and c["malformed_by"]["auth"] == 1


def test_keyed_end_to_end(target_exe, tmp_path):
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil

    (tmp_path / "key").write_bytes(b"a shared secret of the session\n")
    res = run_hil(HILConfig(t_max=0.3), exe=target_exe, key_file=tmp_path / "key")
    s = res.summary()
    assert s["target"]["keyed"] is True and s["target"]["accepted"] > 0 and s["target"]["malformed"] == 0
    assert s["plant"]["malformed"] == 0 and s["plant"]["commands_received"] > 0


def test_stop_after_missing_data_keeps_the_spill_constraint(target_exe, tmp_path, scenario, robot):
    """A moving robot whose states stop coming: the target extrapolates, then stops it; along the
    commanded motion the liquid stays within the limit and the robot comes to rest."""
    from slosh_toolkit.codegen.c_solver import c_controller_factory
    from slosh_toolkit.codegen.hil.target import TargetProcess
    from slosh_toolkit.control.plant import plant_function
    from slosh_toolkit.control.simulator import SimConfig, simulate
    from slosh_toolkit.liquid.pendulum import sloshing_angle

    _, params, _ = scenario
    lim = math.radians(10)
    sim = simulate(SimConfig(scenario="thesis-sim", alpha_lim=lim, solver="c", t_max=0.5),
                   controller_factory=c_controller_factory())
    k = sim.t.size - 1  # mid-motion, fast, the liquid near its limit
    q, qd, p = sim.q[k], sim.qd[k], sim.p[k]
    assert np.linalg.norm(robot.jac_np(q)[:3] @ qd) > 0.3  # really moving
    cmds = []
    with TargetProcess(target_exe, make_config(tmp_path, scenario, stop_after=5)) as proc:
        h = Harness(proc)
        h.send_state(0, q, qd, np.array([p[0] - math.pi / 2, p[1], p[2], p[3]]))
        while len(cmds) < 250:
            c = h.recv(timeout=1.0)
            assert c is not None
            cmds.append(c)
        h.close()
    assert cmds[0].seq == 0 and not cmds[0].extrapolated
    assert all(c.extrapolated for c in cmds[1:]) and [c.seq for c in cmds] == list(range(250))
    assert not any(c.stopping for c in cmds[:5]) and all(c.stopping for c in cmds[5:])
    plant = plant_function(robot)
    alpha = []
    for c in cmds:  # the motion the commands describe, and the liquid along it
        np.testing.assert_allclose(c.q_ref, q + TS * qd + 0.5 * TS * TS * c.u, rtol=0, atol=1e-12)
        assert c.status in (0, 2)
        p = np.asarray(plant(p, q, qd, c.u, params.vector(), TS)[0]).ravel()
        q, qd = c.q_ref, c.qd_ref
        alpha.append(float(sloshing_angle(p[0], p[2])))
    assert max(alpha) <= lim + math.radians(0.25)
    assert np.max(np.abs(qd)) < 1e-3  # at rest
    assert proc.counters["stopping"] >= 245


def test_angle_feedback_is_differentiated(target_exe, tmp_path, scenario):
    from slosh_toolkit.codegen.hil.target import TargetProcess

    sc, _, _ = scenario
    with TargetProcess(target_exe, make_config(tmp_path, scenario, grace_us=1e5)) as proc:
        h = Harness(proc)
        for seq, ang in enumerate((0.0, 0.01, 0.02)):
            h.send_state(seq, sc.q0_array(), np.zeros(6), np.array([ang, 99.0, -ang, 99.0]), pk.LIQUID_ANGLE)
            c = h.recv()
            assert c is not None and c.seq == seq and np.all(np.isfinite(c.u))
        h.close()
    assert proc.counters["accepted"] == 3


def test_frames_to_a_target_without_a_filter_are_counted_unused_and_hostile_frames_refused(target_exe, tmp_path,
                                                                                        scenario):
    from slosh_toolkit.codegen.hil.target import TargetProcess
    from slosh_toolkit.control.estimator import EstimatorConfig, SloshEstimator

    sc, params, _ = scenario
    with TargetProcess(target_exe, make_config(tmp_path, scenario, grace_us=1e5)) as proc:
        h = Harness(proc)
        for seq in range(3):
            h.send_state(seq, sc.q0_array(), np.zeros(6), np.array([0.01, 0.05, 0.0, 1.0]), pk.LIQUID_FRAME)
            assert h.recv() is not None
        h.close()
    assert proc.counters["frames_unused"] == 3 and proc.counters["frames_applied"] == 0
    setup = SloshEstimator(params, EstimatorConfig(Ts=TS)).setup_vector()
    conf = make_config(tmp_path, scenario, grace_us=1e5, estimator=setup)
    with TargetProcess(target_exe, conf) as proc:
        h = Harness(proc)
        for seq, frame in enumerate(([0.01, 0.0, 0.0, 1.0], [0.5, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0])):
            h.send_state(seq, sc.q0_array(), np.zeros(6), np.array(frame), pk.LIQUID_FRAME)  # an outlier second
            c = h.recv()
            assert c is not None and np.all(np.isfinite(c.u)) and np.allclose(c.u, 0.0, atol=1e-9)  # held at rest
        h.close()
    assert proc.counters["frames_applied"] == 1 and proc.counters["frames_refused"] == 1
    assert proc.counters["est_settled_seq"] == -1


@pytest.mark.parametrize("content, fragment", [
    ("prm 22 0.01 9.81\ntarget 0 0 0 0\n", "needs the lines cfg"),
    ("bogus 1\n", "unknown key bogus"),
    ("stop_after 0\n", "bad value of stop_after"),
    ("estimator 1 2 3\n", "bad value of estimator"),
    ("kappa 11\n", "bad value of kappa"),
    ("event 1 2 0 0 0 0\n", "bad value of event"),
    ("event 1 0 0 0 0\n", "bad value of event"),
    ("event 2 1 0 0 0 0\nevent 1 1 0 0 0 0\n", "bad value of event"),
    ("event 1 0 nan 0 0 0\n", "bad value of event"),
])
def test_bad_configuration_exits_2(target_exe, tmp_path, content, fragment):
    import subprocess

    f = tmp_path / "bad.conf"
    f.write_text(content)
    p = subprocess.run([str(target_exe), "--config", str(f)], capture_output=True, text=True, timeout=10)
    assert p.returncode == 2 and fragment in p.stderr


def test_bad_arguments_exit_2(target_exe, tmp_path):
    import subprocess

    for args in ([], ["--port", "70000", "--config", "x"], ["--frobnicate"], ["--config", str(tmp_path / "none")]):
        p = subprocess.run([str(target_exe), *args], capture_output=True, text=True, timeout=10)
        assert p.returncode == 2 and p.stderr


@pytest.mark.parametrize("args, fragment", [
    (["--peer", "127.0.0.1"], "--peer needs"),
    (["--peer", "localhost:5"], "--peer needs"),
    (["--peer", "127.0.0.1:0"], "--peer needs"),
    (["--peer", "127.0.0.1:70000"], "--peer needs"),
    (["--die-with-parent", "x"], "--die-with-parent needs"),
    (["--die-with-parent", "0"], "--die-with-parent needs"),
    (["--key-file", "KEYDIR/none"], "cannot open key file"),
    (["--key-file", "KEYDIR/short"], "16 to 1024 bytes"),
])
def test_bad_options_exit_2(target_exe, tmp_path, scenario, args, fragment):
    import subprocess

    (tmp_path / "short").write_bytes(b"0123456789\n")
    args = [a.replace("KEYDIR", str(tmp_path)) for a in args]
    p = subprocess.run([str(target_exe), "--config", str(make_config(tmp_path, scenario)), *args], capture_output=True,
                       text=True, timeout=10)
    assert p.returncode == 2 and fragment in p.stderr, p.stderr


def test_die_with_parent_refuses_a_parent_that_is_gone(target_exe, tmp_path, scenario):
    import os
    import subprocess

    not_parent = os.getppid()  # alive, but not the target's parent
    p = subprocess.run([str(target_exe), "--config", str(make_config(tmp_path, scenario)), "--die-with-parent",
                        str(not_parent)], capture_output=True, text=True, timeout=10)
    assert p.returncode == 1 and "is gone" in p.stderr


def _exe(pid):
    """The executable of process ``pid`` (None once it has exited: a child of a moment, such as the
    compiler a build starts, may be gone between the listing and the look)."""
    from pathlib import Path

    try:
        return Path(f"/proc/{pid}/exe").resolve(strict=True)
    except OSError:
        return None


def _children(pid):
    """Process ids whose parent is ``pid`` (from /proc)."""
    from pathlib import Path

    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def _gone(pid):
    """The process has exited (no /proc entry, or a zombie nobody reaped yet)."""
    from pathlib import Path

    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except OSError:
        return True


def test_killing_slosh_hil_ends_the_target(target_exe, tmp_path):
    """SIGKILL of 'slosh hil' (no chance to clean up) still ends its slosh-hil-target
    (--die-with-parent: PR_SET_PDEATHSIG)."""
    import signal
    import subprocess
    import sys
    from pathlib import Path

    if not Path("/proc/self/stat").exists():
        pytest.skip("needs /proc")
    hil = subprocess.Popen([sys.executable, "-m", "slosh_toolkit.cli", "hil", "--scenario", "thesis-sim", "--alpha-lim", "15",
                            "--t-max", "60", "--target", str(target_exe), "--out", str(tmp_path / "h.h5")],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        kids = []
        while not kids and time.monotonic() < deadline and hil.poll() is None:
            kids = [k for k in _children(hil.pid) if _exe(k) == Path(target_exe).resolve()]
            time.sleep(0.05)
        assert kids, "slosh hil did not start its target"
        (target,) = kids
        hil.send_signal(signal.SIGKILL)
        hil.wait(timeout=30)
        deadline = time.monotonic() + 10
        while not _gone(target) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert _gone(target), "slosh-hil-target survived its parent"
    finally:
        if hil.poll() is None:
            hil.kill()
            hil.wait()


@pytest.mark.slow  # over 15 s: the default run stays near 10 minutes; CI runs the slow ones too
def test_codegen_target_serves_target_conf_standalone(capsys, tmp_path):
    """'slosh codegen --out DIR' writes DIR/target.conf (what 'slosh hil' would start for the
    scenario); 'DIR/slosh-hil-target --config DIR/target.conf --port 0' names its port on its
    first line and answers a state packet of docs/hil.md with a finite command."""
    import json
    import signal
    import subprocess

    from clihelp import slosh

    from slosh_toolkit.codegen.hil.target import scenario_config, write_config
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.robots.scenarios import get_container, get_scenario

    out = tmp_path / "gen"
    r = slosh(capsys, "codegen", "--out", out, "--json")
    assert r.code == 0, r.err
    assert "target.conf" in r.json()["files"]
    want = write_config(tmp_path / "want.conf", scenario_config("thesis-sim", QCQPConfig(),
                                                                get_container("mug").params(), "shaped"))
    assert (out / "target.conf").read_text() == want.read_text()
    p = subprocess.Popen([str(out / "slosh-hil-target"), "--config", str(out / "target.conf"), "--port", "0"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()
        assert line.startswith("slosh-hil-target listening on 127.0.0.1:"), line
        port = int(line.strip().rsplit(":", 1)[1])
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(5.0)
        q0 = get_scenario("thesis-sim").q0_array()
        sock.sendto(pk.encode_state(pk.State(0, 0, q0, np.zeros(6), np.zeros(4))), ("127.0.0.1", port))
        cmd, code = pk.decode_command(sock.recv(1024))
        sock.close()
        assert code == 0 and cmd.seq == 0 and cmd.status == 0 and not cmd.extrapolated
        assert np.all(np.isfinite(cmd.u)) and np.all(np.isfinite(cmd.q_ref)) and np.all(np.isfinite(cmd.qd_ref))
    finally:
        p.send_signal(signal.SIGTERM)
        stdout, _ = p.communicate(timeout=10)
    assert p.returncode == 0 and json.loads(stdout.strip().splitlines()[-1])["accepted"] == 1


def test_sigint_ends_the_target_cleanly(target_exe, tmp_path, scenario):
    import signal

    from slosh_toolkit.codegen.hil.target import TargetProcess

    proc = TargetProcess(target_exe, make_config(tmp_path, scenario))
    with proc:
        proc.proc.send_signal(signal.SIGINT)
        time.sleep(0.05)
    assert proc.returncode == 0 and proc.counters["received"] == 0


def _run_on_time(cfg, exe, tries: int = 3, faults: bool = False, **kw):
    """A real-time run on a loaded 2-core machine can miss deadlines for reasons outside the code
    under test (other processes); rerun, at most ``tries`` times, until a run misses none. With
    injected ``faults`` (drops miss deadlines by design) a run is rerun when it breaks the limit
    or does not stop: a plant delayed by a few periods is handled (the plant uses the commands
    the target answered from its prediction, test_a_plant_the_machine_delays_keeps_the_limit),
    but a machine so loaded that the Python plant's own step takes longer than a period cannot
    run the loop in real time at all; three such runs in a row fail the test."""
    from slosh_toolkit.codegen.hil.session import run_hil

    for _ in range(tries):
        res = run_hil(cfg, exe=exe, **kw)
        s = res.summary()
        ok = (s["peak_alpha"] <= cfg.alpha_lim + math.radians(0.25) and s["stopped"]) if faults \
            else s["deadline_misses"] == 0
        if ok:
            break
    return res


def test_end_to_end_reaches_the_target_within_the_limit(target_exe, tmp_path):
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.files.logs import read_trajectory_log

    lim = math.radians(15)
    res = _run_on_time(HILConfig(alpha_lim=lim, t_max=8.0), target_exe)
    s = res.summary()
    assert s["stopped"] and s["final_error"] <= 1e-3
    assert s["peak_alpha"] <= lim + math.radians(0.25)
    assert s["lost_packets"] == 0 and s["target"]["malformed"] == 0
    assert s["cycles"] == res.run.t.size and np.isfinite(s["compute_us"]["median"])
    res.write(tmp_path / "hil.h5")
    data, attrs = read_trajectory_log(tmp_path / "hil.h5")
    assert {"roundtrip_us", "compute_us", "deadline_miss", "source"} <= set(data)
    assert attrs["solver"] == "hil-c" and attrs["config"]["drop_rate"] == 0.0


def test_camera_feedback_runs_the_estimator_in_the_target(target_exe):
    """The camera loop (docs/hil.md): the plant sends camera frames (30 Hz, 50 ms late, noisy, some lost), the target's
    filter (slosh_est) fuses them; the liquid starts at 6 deg, unknown to the target's model."""
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig

    lim = math.radians(7)
    from slosh_toolkit.codegen.hil.session import run_hil

    res = run_hil(HILConfig(alpha_lim=lim, t_max=6.0, feedback="camera", initial_alpha_deg=6.0, lockstep=True),
                  exe=target_exe)
    s, c = res.summary(), res.target_counters
    assert s["stopped"] and s["peak_alpha"] <= lim + math.radians(0.25)
    assert c["frames_applied"] > 100 and c["frames_unused"] == 0 and c["malformed"] == 0
    assert 0 < c["est_settled_seq"] < 250  # held at rest until the estimate settled, then moved
    assert np.all(np.abs(res.run.q[: c["est_settled_seq"]] - res.run.q[0]) < 1e-6)


def test_a_lockstep_run_is_the_same_run_whatever_the_machines_timing(target_exe):
    """Lockstep (docs/hil.md): a plant the machine holds 10 ms (2.5 periods) before every tenth state
    misses no deadline, the target extrapolates nothing, and the run is the undisturbed one, bit for
    bit (in real time those stalls make the target answer from its prediction:
    test_a_plant_the_machine_delays_keeps_the_limit)."""
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil

    cfg = HILConfig(alpha_lim=math.radians(15), t_max=2.0, lockstep=True)
    base = run_hil(cfg, exe=target_exe)
    held = run_hil(cfg, exe=target_exe, stall=lambda k: 0.010 if k % 10 == 0 and 50 <= k <= 300 else 0.0)
    for res in (base, held):
        s = res.summary()
        assert s["deadline_misses"] == 0 and s["extrapolated_commands"] == 0 and s["target"]["extrapolated"] == 0
        assert s["config"]["lockstep"] is True
    assert np.min(held.run.send_lateness_us[50:300:10]) >= 9e3  # the plant really was held
    np.testing.assert_array_equal(held.run.qdd, base.run.qdd)
    np.testing.assert_array_equal(held.run.p, base.run.p)


def test_the_hil_demo_runs_its_first_case_again_in_lockstep(tmp_path):
    from slosh_toolkit.experiments.hil_demo import HILDemoConfig, public, run, section

    res = run(HILDemoConfig(cases=HILDemoConfig.cases[:1], t_max=2.0), tmp_path)
    rt, ls = res["cases"]
    assert ls["case"] == "nominal, lockstep" and ls["deadline_misses"] == 0 and ls["cycles"] == rt["cycles"]
    twin = public(res)["lockstep"]
    assert twin["lockstep_misses"] == 0 and 0 < twin["lockstep_wall_s"] and 0 < twin["realtime_wall_s"]
    if twin["realtime_misses"] == 0:  # the same run (a loaded machine's misses would change the real-time one)
        assert twin["max_dq_rad"] <= 1e-6
    assert any("lockstep" in b for b in section(res).blocks) and (tmp_path / ls["figure"]).is_file()


def test_lockstep_refuses_the_faults_of_a_real_time_link():
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.errors import ParameterError

    for kw in ({"drop_rate": 0.05}, {"delay_ms": 2.0}):
        with pytest.raises(ParameterError, match="lockstep.*" + next(iter(kw))):
            HILConfig(lockstep=True, **kw)
    with pytest.raises(ParameterError, match="lockstep must be True or False"):
        HILConfig(lockstep=1)
    assert HILConfig(lockstep=True).target_grace_us == 1e6 and HILConfig(grace_us=500.0).target_grace_us == 500.0


def test_end_to_end_with_dropped_packets(target_exe):
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig

    lim = math.radians(15)
    res = _run_on_time(HILConfig(alpha_lim=lim, t_max=8.0, drop_rate=0.05, seed=3), target_exe, faults=True)
    s = res.summary()
    dropped = s["plant"]["states_dropped"] + s["plant"]["commands_dropped"]
    # a dropped state is lost; a dropped command may be made up for: after a sequence
    # resynchronisation the target answers a cycle it had answered from its prediction again
    assert dropped > 0 and s["lost_packets"] >= s["plant"]["states_dropped"] > 0
    assert s["peak_alpha"] <= lim + math.radians(0.25) and s["stopped"]
    assert s["extrapolated_commands"] > 0 and s["target"]["extrapolated"] > 0
    assert np.all(np.isfinite(res.run.q)) and np.all(np.isfinite(res.run.qdd))


def test_a_plant_the_machine_delays_keeps_the_limit(target_exe):
    """The dropped-packet run that once peaked at 41.8 deg on a loaded CI machine: the Python
    plant, held 10 ms (2.5 periods) before every tenth cycle's state, on top of 5 % drops. The
    target answers those cycles from its prediction before their states arrive; the plant uses
    these commands (its slot runs from the send, a command answered ahead is kept for its
    cycle) instead of holding its last acceleration while it catches up, which drove the loop
    out of the limit and kept the robot from settling (before the fix, on a loaded 2-core
    machine: 40 to 86 deg, or no stop within 2 s of the undisturbed motion time, in each of six
    runs; after: 15.0 deg, stopped at 1.44-1.45 s)."""
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig

    lim = math.radians(15)

    def stall(k):
        return 0.010 if k % 10 == 0 and 50 <= k <= 600 else 0.0

    res = _run_on_time(HILConfig(alpha_lim=lim, t_max=4.0, drop_rate=0.05, seed=3), target_exe, faults=True,
                       stall=stall)
    s = res.summary()
    assert np.min(res.run.send_lateness_us[50:600:10]) >= 9e3  # the plant really was late
    assert s["peak_alpha"] <= lim + math.radians(0.25)
    assert s["stopped"] and s["motion_time"] < 2.0  # undisturbed: 1.44 s
    assert s["extrapolated_commands"] > 0 and s["target"]["seq_resyncs"] > 0


def test_cli_hil(capsys, tmp_path):
    from clihelp import assert_bad_input, slosh

    r = slosh(capsys, "hil", "--scenario", "thesis-sim", "--alpha-lim", "15", "--t-max", "0.4", "--out",
              tmp_path / "h.h5", "--plot", tmp_path / "figs", "--json")
    assert r.code == 0, r.err
    d = r.json()
    assert {"cycles", "deadline_misses", "lost_packets", "compute_us", "roundtrip_us"} <= set(d)
    assert set(d["compute_us"]) == {"median", "p99", "max"} and d["cycles"] == 101
    assert (tmp_path / "h.h5").is_file() and (tmp_path / "figs" / "hil_latency.png").is_file()
    assert_bad_input(slosh(capsys, "hil", "--scenario", "thesis-sim", "--alpha-lim", "15", "--drop-rate", "1",
                           "--out", tmp_path / "x.h5"), "--drop-rate")
    assert_bad_input(slosh(capsys, "hil", "--scenario", "nope", "--alpha-lim", "15", "--out", tmp_path / "x.h5"),
                     "nope")
    assert_bad_input(slosh(capsys, "hil", "--scenario", "thesis-sim", "--alpha-lim", "15", "--target",
                           tmp_path / "none", "--out", tmp_path / "x.h5"), "not a file")
    (tmp_path / "short.key").write_bytes(b"short\n")
    assert_bad_input(slosh(capsys, "hil", "--scenario", "thesis-sim", "--alpha-lim", "15", "--key-file",
                           tmp_path / "short.key", "--out", tmp_path / "x.h5"), "--key-file", "16 to 1024 bytes")
    assert_bad_input(slosh(capsys, "hil", "--scenario", "thesis-sim", "--alpha-lim", "15", "--peer", "nowhere",
                           "--out", tmp_path / "x.h5"), "peer", "IPV4ADDR:PORT")


def test_cli_hil_keyed_with_peer(capsys, tmp_path):
    """--key-file and --peer: the plant binds the peer address, every packet is keyed."""
    from clihelp import slosh

    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # a port that was free a moment ago
    (tmp_path / "hil.key").write_bytes(bytes(range(48)))
    r = slosh(capsys, "hil", "--scenario", "thesis-sim", "--alpha-lim", "15", "--t-max", "0.2", "--key-file",
              tmp_path / "hil.key", "--peer", f"127.0.0.1:{port}", "--out", tmp_path / "h.h5", "--json")
    assert r.code == 0, r.err
    t = r.json()["target"]
    assert t["keyed"] is True and t["peer"] == f"127.0.0.1:{port}" and t["accepted"] > 0 and t["malformed"] == 0


def test_target_calls_no_allocator(target_exe):
    """The target's own code (loop, codec, OTG, generated step) never calls the allocator; only
    libc's stdio may, at start-up and exit."""
    import shutil
    import subprocess

    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm not available")
    undef = subprocess.run([nm, "-u", str(target_exe)], capture_output=True, text=True).stdout.split()
    names = {s.split("@")[0] for s in undef}
    assert names and not names & {"malloc", "calloc", "realloc", "free"}
    # of DAQP (the MPC's solver, a shared library beside it) only the calls that do not allocate
    from slosh_toolkit.codegen.mpc_binding import DAQP_CALLS

    daqp = {n for n in names if "daqp" in n or n in {"update_ldp", "activate_constraints"}}
    assert daqp and daqp <= DAQP_CALLS


def test_end_to_end_shaped_controller_stops_at_5_deg(target_exe):
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig

    lim = math.radians(5)
    from slosh_toolkit.codegen.hil.session import run_hil

    res = run_hil(HILConfig(alpha_lim=lim, t_max=8.0, controller="shaped", lockstep=True), exe=target_exe)
    s = res.summary()
    assert s["stopped"] and s["final_error"] <= 1e-3 and s["peak_alpha"] <= lim + math.radians(0.25)
    assert s["config"]["controller"] == "shaped"
