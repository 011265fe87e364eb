"""The tilting container's liquid model (issue 33, toolkit/liquid/tilt.py): upright paths keep
today's numbers bit for bit; a steady tilt leaves the liquid level (the angle from the axis is the
tilt, the wall height R tan(beta)); the kinematics of a known rotation; leaning into the
acceleration calms the liquid seen from the container; the domain; the validation on the real
tilted recordings (skipped without them)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slosh_toolkit.liquid.pendulum import SloshParams

PARAMS = SloshParams(19.05, 0.0067)
R = 0.049


def _quat_x(beta):
    """Quaternions (N, 4) of rotations by ``beta`` (N,) [rad] about the world x axis."""
    b = np.asarray(beta, float)
    return np.column_stack([np.sin(b / 2), 0 * b, 0 * b, np.cos(b / 2)])


def _path(n=801, T=2.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, T, n)
    s = np.sin(np.pi * t / T) ** 2
    pos = np.column_stack([0.3 * s * rng.uniform(0.5, 1.5), -0.2 * s * rng.uniform(0.5, 1.5), 0.05 * s])
    return t, pos


@pytest.mark.parametrize("model", ["pendulum", "modal", "rotating", "nonlinear"])
@pytest.mark.parametrize("seed", [0, 1])
def test_an_upright_orientation_gives_todays_prediction_bit_for_bit(model, seed):
    from slosh_toolkit.liquid.prediction import predict

    t, pos = _path(seed=seed)
    rng = np.random.default_rng(seed + 10)
    yaw = np.cumsum(rng.uniform(0.0, 0.01, t.size))  # a turn about the vertical: still upright
    quat = np.column_stack([0 * t, 0 * t, np.sin(yaw / 2), np.cos(yaw / 2)])
    kw = {"radius": R, "fill": 0.08, "model": model, "settle": 1.0}
    a = predict(t, pos, PARAMS, quat=quat if model == "rotating" else None, **kw)
    b = predict(t, pos, PARAMS, quat=quat, pivot_height=0.08, **kw)
    np.testing.assert_array_equal(a.alpha, b.alpha)
    np.testing.assert_array_equal(a.wall_height, b.wall_height)
    assert "max_tilt" not in b.settings


@pytest.mark.parametrize("deg", [5.0, 20.0, 40.0])
@pytest.mark.parametrize("h", [0.0, 0.08])
def test_a_steady_tilt_leaves_the_liquid_level(deg, h):
    """The container leans slowly to beta and stays: the liquid stays level, so from the container's
    axis the angle is beta and the wall height R tan(beta) (the recordings' README)."""
    from slosh_toolkit.liquid.prediction import predict

    t = np.linspace(0.0, 4.0, 2001)
    beta = math.radians(deg) * np.clip(t / 3.0, 0.0, 1.0) ** 2 * (3 - 2 * np.clip(t / 3.0, 0.0, 1.0))
    p = predict(t, np.zeros((t.size, 3)), PARAMS, radius=R, quat=_quat_x(beta), pivot_height=h, settle=0.5)
    end = p.t >= 3.9
    assert float(np.max(np.abs(p.alpha[end] - math.radians(deg)))) < math.radians(0.3)
    assert float(np.max(np.abs(p.wall_height[end] - R * math.tan(math.radians(deg))))) < 1e-3
    assert p.settings["max_tilt"] == pytest.approx(math.radians(deg), abs=1e-9)


def test_the_angular_rates_and_the_pivot_of_a_known_rotation():
    """A constant rate w about x: omega = (w, 0, 0), no angular acceleration; the pivot h up the
    axis has the centripetal acceleration w^2 h towards the rotation axis."""
    from slosh_toolkit.liquid.tilt import angular_rates, pivot_acceleration, rotation_matrices

    w, h = 0.7, 0.08
    t = np.linspace(0.0, 1.0, 501)
    q = _quat_x(w * t)
    dq = np.column_stack([0.5 * w * np.cos(w * t / 2), 0 * t, 0 * t, -0.5 * w * np.sin(w * t / 2)])
    ddq = np.column_stack([-0.25 * w * w * np.sin(w * t / 2), 0 * t, 0 * t, -0.25 * w * w * np.cos(w * t / 2)])
    om, omd = angular_rates(q, dq, ddq)
    np.testing.assert_allclose(om, np.tile([w, 0.0, 0.0], (t.size, 1)), atol=1e-12)
    np.testing.assert_allclose(omd, 0.0, atol=1e-12)
    Rm = rotation_matrices(q)
    a = pivot_acceleration(np.zeros((t.size, 3)), Rm, om, omd, h)
    np.testing.assert_allclose(a, -w * w * h * Rm[:, :, 2], atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", Rm, Rm), np.tile(np.eye(3), (t.size, 1, 1)), atol=1e-12)


def test_leaning_into_the_acceleration_calms_the_liquid_seen_from_the_container():
    """The waiter's rule: the axis along the apparent gravity (g minus the acceleration) keeps the
    liquid nearly still in the container, far below the upright container's angle."""
    from slosh_toolkit.liquid.prediction import predict

    t = np.linspace(0.0, 3.0, 1501)
    T = 2.0
    tau = np.clip(t / T, 0, 1)
    y = 0.4 * (10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5)  # a smooth rest-to-rest move along y
    ay = 0.4 * (60 * tau - 180 * tau ** 2 + 120 * tau ** 3) / T ** 2
    pos = np.column_stack([0 * t, y, 0 * t])
    up = predict(t, pos, PARAMS, radius=R, settle=1.0)
    lean = -np.arctan2(ay, 9.81)  # about x: the axis' top towards the acceleration
    tilted = predict(t, pos, PARAMS, radius=R, quat=_quat_x(lean), settle=1.0)
    assert float(np.max(tilted.alpha)) < 0.3 * float(np.max(up.alpha))


def test_a_tilt_beyond_the_domain_is_refused_with_its_value_and_time():
    from slosh_toolkit.errors import DataError
    from slosh_toolkit.liquid.prediction import predict

    t = np.linspace(0.0, 2.0, 401)
    beta = math.radians(60.0) * np.sin(np.pi * t / 4.0) ** 2
    with pytest.raises(DataError, match=r"tilts the container by 60 deg \(at t = 2 s\).*within 45 deg"):
        predict(t, np.zeros((t.size, 3)), PARAMS, radius=R, quat=_quat_x(beta))


def test_the_wall_function_has_no_nan_on_seeded_states():
    from slosh_toolkit.liquid.tilt import rotation_matrices, tilted_wall

    rng = np.random.default_rng(3)
    n = 500
    P = np.column_stack([math.pi / 2 + rng.uniform(-0.6, 0.6, n), rng.normal(0, 3, n), rng.uniform(-0.6, 0.6, n),
                         rng.normal(0, 3, n)])
    q = rng.normal(size=(n, 4))
    q[:, :2] *= 0.3
    q[:, 2] = 0.0
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    wall, alpha = tilted_wall(P, rng.normal(0, 3, (n, 3)), rotation_matrices(q), rng.normal(0, 1, n), 0.846, R, True)
    assert np.all(np.isfinite(wall)) and np.all(wall >= 0) and np.all((alpha >= 0) & (alpha <= math.pi))


def test_the_tilted_model_meets_the_targets_on_the_real_tilted_recordings(real_data_dir, tmp_path):
    """Issue 33, 1: median correlation >= 0.85, mean |peak error| <= 15 %, no case under-predicted
    by more than 10 %, leave-one-out; today's upright model misses them."""
    from slosh_toolkit.experiments.validate_tilt import run, tilt_data_dir

    d = tilt_data_dir(real_data_dir)
    if d is None:
        pytest.skip("the tilted recordings are not beside the upright ones")
    res = run(d, progress=lambda s: None)
    assert len(res["cases"]) == 10
    best = res["summaries"][res["best"]]
    assert best["targets_met"], best
    assert not res["summaries"]["upright model (tilt ignored)"]["targets_met"]
    assert best["median_correlation"] > res["summaries"]["upright model (tilt ignored)"]["median_correlation"] + 0.1
