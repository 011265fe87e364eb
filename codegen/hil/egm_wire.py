"""EGM datagrams on the plant's side (``slosh hil --protocol egm``), with ABB's own message classes.

The simulated robot speaks what an ABB controller does: it sends an ``EgmRobot`` each cycle
(header with its sequence number, time in ms and ``MSGTYPE_DATA``; ``feedBack.joints`` in
degrees) and takes the ``EgmSensor`` answers (``planned.joints`` [deg], ``speedRef.joints``
[deg/s]). The messages are abb-robot-client's ``egm_pb2`` classes, not the project's C codec, so
the two sides are written independently. :func:`decode_sensor` returns a
:class:`slosh_toolkit.codegen.hil.packets.Command` whose ``u`` is NaN (EGM carries positions and
speeds; the plant derives its acceleration from the speed reference).
"""

from __future__ import annotations

import math

import numpy as np

from slosh_toolkit.codegen.hil.packets import Command

__all__ = ["encode_robot", "decode_sensor", "MAX_BYTES"]

MAX_BYTES = 1400


def _pb():
    from abb_robot_client._egm_protobuf import egm_pb2

    return egm_pb2


def encode_robot(seq: int, t_ns: int, q: np.ndarray) -> bytes:
    """An ``EgmRobot`` of joint positions ``q`` [rad] at cycle ``seq``, time ``t_ns`` [ns]."""
    egm = _pb()
    m = egm.EgmRobot()
    m.header.seqno = int(seq) & 0xFFFFFFFF
    m.header.tm = int(t_ns // 1_000_000) & 0xFFFFFFFF
    m.header.mtype = egm.EgmHeader.MSGTYPE_DATA
    m.feedBack.joints.joints.extend(float(x) for x in np.degrees(np.asarray(q, float)))
    m.motorState.state = egm.EgmMotorState.MOTORS_ON
    m.rapidExecState.state = egm.EgmRapidCtrlExecState.RAPID_RUNNING
    return m.SerializeToString()


def decode_sensor(buf: bytes, n_joints: int = 6) -> tuple[Command | None, str]:
    """An ``EgmSensor`` answer as a command (``seq`` = its header's sequence number), or None and
    the reason (``protobuf``, ``header``, ``joints``, ``value``)."""
    egm = _pb()
    m = egm.EgmSensor()
    try:
        m.ParseFromString(bytes(buf))
    except Exception:  # noqa: BLE001 - protobuf's DecodeError and friends
        return None, "protobuf"
    if not m.HasField("header") or not m.header.HasField("seqno") or \
            m.header.mtype != egm.EgmHeader.MSGTYPE_CORRECTION:
        return None, "header"
    q, qd = list(m.planned.joints.joints), list(m.speedRef.joints.joints)
    if len(q) != n_joints or len(qd) != n_joints:
        return None, "joints"
    if not all(math.isfinite(x) for x in (*q, *qd)):
        return None, "value"
    nan = np.full(n_joints, np.nan)
    return Command(seq=m.header.seqno, flags=0, t_ns=int(m.header.tm) * 1_000_000, q_ref=np.radians(q),
                   qd_ref=np.radians(qd), u=nan, status=0, info=0, compute_ns=0), "ok"
