"""``slosh simulate``."""

from __future__ import annotations

import h5py
import numpy as np

from clihelp import assert_bad_input, slosh


def test_simulate_short_run_json_and_log(capsys, tmp_path):
    out = tmp_path / "run.h5"
    r = slosh(capsys, "simulate", "--scenario", "thesis-exp", "--alpha-lim", "inf", "--solver", "piqp",
              "--t-max", "1.0", "--out", out, "--plot", tmp_path, "--json")
    assert r.code == 0, r.err
    d = r.json()
    for k in ("peak_alpha", "motion_time", "final_error", "solve_us", "fallbacks"):
        assert k in d
    assert d["duration"] <= 1.0 + 1e-9
    with h5py.File(out) as f:
        assert f.attrs["scenario"] == "thesis-exp" and f.attrs["Ts"] == 0.004
        assert f["q"].shape[1] == 6 and np.all(np.isfinite(f["alpha"][()]))
    assert len(d["figures"]) == 3


def test_simulate_bad_input(capsys, tmp_path):
    o = tmp_path / "o.h5"
    assert_bad_input(slosh(capsys, "simulate", "--scenario", "moon", "--alpha-lim", "15", "--out", o), "unknown scenario")
    assert_bad_input(slosh(capsys, "simulate", "--scenario", "thesis-sim", "--alpha-lim", "-5", "--out", o), "--alpha-lim")
    assert_bad_input(slosh(capsys, "simulate", "--scenario", "thesis-sim", "--alpha-lim", "15", "--qcqp-period", "0.01",
                           "--out", o), "whole multiple")
    assert_bad_input(slosh(capsys, "simulate", "--scenario", "thesis-sim", "--alpha-lim", "15", "--solver", "cplex",
                           "--out", o), "--solver")
    assert_bad_input(slosh(capsys, "simulate", "--scenario", "thesis-sim", "--alpha-lim", "15", "--container", "cup",
                           "--out", o), "unknown container")
    assert not o.exists()
