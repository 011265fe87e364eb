"""``slosh bench`` on a small recording (the full benchmark runs in the demo)."""

from __future__ import annotations

import pytest

from clihelp import assert_bad_input, slosh


@pytest.mark.slow  # over 15 s: the default run stays near 10 minutes; CI runs the slow ones too
def test_bench_small(capsys, tmp_path):
    png = tmp_path / "b.png"
    r = slosh(capsys, "bench", "--instances", "200", "--repeat", "3", "--skip", "ipopt", "clarabel", "qocogen",
              "--plot", png, "--controller", "shaped", "--step-repeat", "2", "--json")
    assert r.code == 0, r.err
    d = r.json()
    assert d["instances"] == 200
    g = d["solvers"]["generated_c"]
    for k in ("median_us", "p99_us", "max_us", "failures", "max_abs_diff"):
        assert k in g
    assert g["failures"] == 0 and g["max_abs_diff"] <= 1e-6
    assert set(d["solvers"]) == {"generated_c", "python_binding", "piqp_fallback"}
    assert png.stat().st_size > 10_000
    st = d["step"]  # the whole C step of the shaped controller, replayed
    assert st["controller"] == "shaped" and st["steps"] > 1000 and 0 < st["median"] <= st["p99"] <= st["max"]
    assert {r["mode"] for r in st["runs"]} == {"reactive", "shaped"}
    assert all(r["max_abs_du"] <= 1e-6 for r in st["runs"])


def test_bench_bad_input(capsys):
    assert_bad_input(slosh(capsys, "bench", "--instances", "5"), "--instances")
    assert_bad_input(slosh(capsys, "bench", "--skip", "cplex"), "--skip")
    assert_bad_input(slosh(capsys, "bench", "--controller", "fast"), "--controller")
