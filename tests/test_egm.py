"""``slosh egm`` (docs/egm.md): the generated C controller serving ABB's EGM, tested as a robot would
use it, with abb-robot-client's message classes (independent of the project's C codec), hostile
datagrams, the simulated EGM robot of ``slosh hil --protocol egm``, and abb-robot-client's own EGM
client against that simulated robot."""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest

from slosh_toolkit.extras import missing

if missing("egm"):
    pytest.skip(f"the extra 'egm' is not installed ({', '.join(missing('egm'))}): pip install 'slosh-toolkit[egm]'",
                allow_module_level=True)

from abb_robot_client._egm_protobuf import egm_pb2  # noqa: E402 - after the skip

from slosh_toolkit.codegen.hil.target import TargetProcess, scenario_config, write_config  # noqa: E402


@pytest.fixture(scope="module")
def egm_exe():
    """slosh-egm, built once; the tests that run it skip, saying why, without nanopb's C runtime
    (the Debian package libnanopb-dev, which make installs when apt-get can)."""
    from slosh_toolkit.codegen.hil.egm_target import cached_egm, nanopb_runtime_missing

    why = nanopb_runtime_missing()
    if why is not None:
        pytest.skip(why)
    return cached_egm()


def _robot_msg(seq: int, q_deg, mtype=egm_pb2.EgmHeader.MSGTYPE_DATA) -> bytes:
    m = egm_pb2.EgmRobot()
    m.header.seqno = seq
    m.header.tm = seq * 4
    m.header.mtype = mtype
    m.feedBack.joints.joints.extend(float(x) for x in q_deg)
    return m.SerializeToString()


def test_generated_codec_has_no_callbacks_and_no_timestamps(tmp_path):
    from slosh_toolkit.codegen.hil.egm_target import generate_codec

    files = generate_codec(tmp_path)
    h = (tmp_path / "egm.pb.h").read_text()
    assert "pb_callback_t" not in h and "abb_egm_EgmRobot" in h and "joints[12]" in h
    assert all(f.is_file() for f in files)
    for f in (tmp_path / "egm.pb.c", tmp_path / "egm.pb.h"):
        text = f.read_text()
        assert not any(w in text for w in (" at ", "2026", "2025", "UTC"))


def test_every_reply_is_a_valid_egm_sensor_and_hostile_datagrams_are_counted(egm_exe, tmp_path):
    """A robot session with malformed, truncated, foreign-typed, short, NaN, absurd, repeated and
    out-of-order datagrams between the good ones: each good one is answered with an EgmSensor
    whose sequence number is the robot's, every answer is finite, every bad one is counted."""
    from slosh_toolkit.control.qcqp import QCQPConfig
    from slosh_toolkit.robots.scenarios import scenario_liquid

    sc, params = scenario_liquid("thesis-sim")
    # a grace of 1 s: the target waits for this test's robot instead of answering from its prediction,
    # so what is counted does not depend on the machine's timing
    conf = write_config(tmp_path / "egm.conf", scenario_config("thesis-sim", QCQPConfig(alpha_lim=math.radians(10)),
                                                                params, grace_us=1e6))
    rng = np.random.default_rng(20)
    q = np.degrees(sc.q0_array())
    good = _robot_msg(0, q)
    hostile = {"protobuf": [bytes(rng.integers(0, 256, 40, dtype=np.uint8)), good[: len(good) // 2]],
               "length": [b"\x0a" * 2000],
               "header": [_robot_msg(1, q, egm_pb2.EgmHeader.MSGTYPE_CORRECTION)],
               "joints": [_robot_msg(1, q[:5]), _robot_msg(1, [*q, 0.0])],
               "value": [_robot_msg(1, [math.nan, *q[1:]]), _robot_msg(1, [*q[:5], math.inf])],
               "range": [_robot_msg(1, [1e6, *q[1:]])]}
    no_header = egm_pb2.EgmRobot()
    no_header.feedBack.joints.joints.extend(q)
    hostile["header"].append(no_header.SerializeToString())
    replies, sent = [], []
    with TargetProcess(egm_exe, conf, die_with_parent=False) as proc:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(0.2)
        seq = 0
        for k in range(60):
            if k % 6 == 3:  # one of each hostile kind in turn, and repeats / out-of-order seqnos
                for bufs in hostile.values():
                    for b in bufs:
                        s.sendto(b, proc.address)
                s.sendto(_robot_msg(max(seq - 2, 0), q), proc.address)  # out of order
            s.sendto(_robot_msg(seq, q), proc.address)
            sent.append(seq)
            try:
                while True:
                    buf, _ = s.recvfrom(4096)
                    r = egm_pb2.EgmSensor()
                    r.ParseFromString(buf)
                    replies.append(r)
                    if r.header.seqno == seq:
                        break
            except socket.timeout:
                pass
            if replies and replies[-1].header.seqno == seq:
                q = np.array(replies[-1].planned.joints.joints)  # the robot follows the plan
            seq += 1
            time.sleep(0.004)
        s.close()
    c = proc.counters
    assert proc.returncode == 0
    assert {r.header.seqno for r in replies} >= set(sent[1:])
    for r in replies:
        assert r.header.mtype == egm_pb2.EgmHeader.MSGTYPE_CORRECTION
        assert len(r.planned.joints.joints) == 6 and len(r.speedRef.joints.joints) == 6
        assert np.all(np.isfinite(r.planned.joints.joints)) and np.all(np.isfinite(r.speedRef.joints.joints))
    n_bad = sum(len(v) for v in hostile.values()) * 10
    assert c["malformed"] == n_bad
    for reason, bufs in hostile.items():
        assert c["malformed_by"][reason] == 10 * len(bufs), reason
    assert c["out_of_order"] == 10 and c["stale"] == 0 and c["accepted"] == 60 and c["extrapolated"] == 0


@pytest.mark.parametrize("lim_deg, drop", [(15.0, 0.0), (5.0, 0.0), (5.0, 0.05)])
def test_the_simulated_egm_robot_reaches_the_target_within_the_limit(egm_exe, lim_deg, drop):
    """``slosh hil --protocol egm``: the plant as an ABB robot (EgmRobot out, EgmSensor in) against
    slosh-egm: within 1 mm of the target, the liquid within the limit, at 15 and 5 deg."""
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil

    lim = math.radians(lim_deg)
    # without drops in lockstep (docs/hil.md: free of the machine's timing); with drops in real time
    cfg = HILConfig(alpha_lim=lim, t_max=6.0, protocol="egm", drop_rate=drop, lockstep=drop == 0)
    for _ in range(3 if drop else 1):  # a loaded machine can miss deadlines; see test_hil._run_on_time
        res = run_hil(cfg, exe=egm_exe)
        s = res.summary()
        if s["stopped"] and s["peak_alpha"] <= lim + math.radians(0.05):
            break
    assert s["stopped"] and s["final_error"] <= 1e-3
    assert s["peak_alpha"] <= lim + math.radians(0.05)
    assert s["target"]["malformed"] == 0 and s["plant"]["malformed"] == 0


def test_abb_robot_clients_egm_client_runs_against_the_simulated_robot():
    """abb-robot-client's own EGM class receives the simulated robot's EgmRobot datagrams (joints,
    motors on, RAPID running) and its EgmSensor answers parse on the robot's side."""
    from abb_robot_client.egm import EGM

    from slosh_toolkit.codegen.hil.rt_plant import HILConfig, run_plant
    from slosh_toolkit.robots.irb140 import IRB140
    from slosh_toolkit.robots.scenarios import scenario_liquid

    client = EGM(port=0)
    port = client.socket.getsockname()[1]
    got, stop = [], threading.Event()

    def serve():
        while not stop.is_set():
            ok, state = client.receive_from_robot(timeout=0.05)
            if ok:
                got.append(state)
                client.send_to_robot(state.joint_angles, speed_ref=np.zeros(6))

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    sc, params = scenario_liquid("thesis-sim")
    robot = IRB140()
    try:
        run = run_plant(HILConfig(t_max=0.6, protocol="egm"), ("127.0.0.1", port), params, robot,
                        robot.fk_np(sc.qT_array())[:4], sc.q0_array())
    finally:
        stop.set()
        th.join(timeout=2)
        client.close()
    assert len(got) >= 50  # of the 150 cycles (a loaded machine can starve the client's thread)
    assert all(st.motors_on and st.rapid_running for st in got)
    np.testing.assert_allclose(got[0].joint_angles, np.degrees(sc.q0_array()), atol=1e-9)
    assert run.counters["commands_received"] >= 50 and run.counters["malformed"] == 0


def test_cli_slosh_egm_serves_and_prints_its_counters(capsys, egm_exe, tmp_path):
    """``slosh egm ... --max-cycles 30``: a robot on loopback is answered 30 times; the command
    exits 0 with the counters as JSON; bad options are refused."""
    from clihelp import assert_bad_input, slosh

    with socket.socket() as t:
        t.bind(("127.0.0.1", 0))
        port = t.getsockname()[1]
    answers, done = [], threading.Event()

    def robot():
        from slosh_toolkit.robots.scenarios import get_scenario

        q = np.degrees(get_scenario("thesis-sim").q0_array())
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(0.05)
        seq = 0
        deadline = time.monotonic() + 60
        while not done.is_set() and time.monotonic() < deadline:
            s.sendto(_robot_msg(seq, q), ("127.0.0.1", port))
            try:
                buf, _ = s.recvfrom(4096)
                r = egm_pb2.EgmSensor()
                r.ParseFromString(buf)
                answers.append(r.header.seqno)
                seq += 1
            except (socket.timeout, ConnectionRefusedError):
                time.sleep(0.05)
        s.close()

    th = threading.Thread(target=robot, daemon=True)
    th.start()
    r = slosh(capsys, "egm", "--scenario", "thesis-sim", "--alpha-lim", "10", "--port", str(port), "--max-cycles",
              "30", "--grace-us", "1e6", "--target", str(egm_exe), "--log", tmp_path / "run.h5", "--json")
    done.set()
    th.join(timeout=5)
    assert r.code == 0, r.err
    d = r.json()
    assert d["sent"] == 30 and d["malformed"] == 0 and d["listening"] == f"127.0.0.1:{port}"
    assert answers[:5] == [0, 1, 2, 3, 4]
    import h5py

    with h5py.File(tmp_path / "run.h5") as f:
        assert d["log_cycles"] == 30 and f["q"].shape == (30, 6) and f["liquid"].shape == (30, 4)
        np.testing.assert_array_equal(f["seq"][:5], [0, 1, 2, 3, 4])
        assert np.all(np.isfinite(f["q_ref"][()])) and f.attrs["alpha_lim"] == pytest.approx(math.radians(10))
    assert_bad_input(slosh(capsys, "egm", "--scenario", "thesis-sim", "--alpha-lim", "10", "--port", "70000"), "port")
    assert_bad_input(slosh(capsys, "egm", "--scenario", "thesis-sim", "--port", "6510"), "--alpha-lim")
    assert_bad_input(slosh(capsys, "egm", "--scenario", "thesis-sim", "--alpha-lim", "10", "--port", "0", "--bind",
                           "robot.local", "--target", str(egm_exe)), "--bind")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:  # the port is taken
        busy.bind(("127.0.0.1", 0))
        taken = busy.getsockname()[1]
        assert_bad_input(slosh(capsys, "egm", "--scenario", "thesis-sim", "--alpha-lim", "10", "--port", str(taken),
                               "--target", str(egm_exe)), "did not start")


def test_camera_frames_reach_the_targets_filter_over_egm(egm_exe):
    """Over EGM the robot sends no liquid: a camera sends its frames to the same port (docs/hil.md's
    state packets with flags 4); the filter in slosh-egm fuses them. The liquid starts at 6 deg,
    unknown to the model; the limit is 7 deg."""
    from slosh_toolkit.codegen.hil.rt_plant import HILConfig
    from slosh_toolkit.codegen.hil.session import run_hil

    lim = math.radians(7.0)
    cfg = HILConfig(alpha_lim=lim, t_max=6.0, protocol="egm", feedback="camera", initial_alpha_deg=6.0, lockstep=True)
    res = run_hil(cfg, exe=egm_exe)
    s, c = res.summary(), res.target_counters
    assert s["stopped"] and s["final_error"] <= 1e-3 and s["peak_alpha"] <= lim + math.radians(0.25)
    assert c["camera_datagrams"] > 100 and c["frames_applied"] > 100 and c["malformed"] == 0
    assert c["est_settled_seq"] > 0  # the robot waited for the estimate before moving
