"""The demo writes a report whose every figure exists and whose numbers are the run's."""

from __future__ import annotations

import json
import math
import re

import pytest

from experiments.demo import DemoConfig, run_demo


@pytest.mark.slow  # about 18 minutes: the whole demo (CI runs the slow tests too)
def test_demo_writes_report_with_figures(tmp_path):
    summary = run_demo(DemoConfig(out=str(tmp_path), accuracy_runs=2, bench_instances=200, real_forced=False))
    report = (tmp_path / "report.md").read_text()
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert figures
    for f in figures:
        assert (tmp_path / f).stat().st_size > 5_000, f
    assert "Table 5.2" in report and "23.31" in report
    assert json.loads((tmp_path / "demo.config.json").read_text())["out"] == str(tmp_path)
    assert json.loads((tmp_path / "mug.json").read_text())["wn"] == 22.65
    assert summary["predict"]["predictions"]["identified"]["peak_alpha_deg"] > 15
    assert "{{" not in report and "{%" not in report
    assert all(r["code"] == 2 and r["intact"] for r in summary["hostile"]) and "Hostile input" in report
    for r in summary["offline_frontier"]:  # every plan found holds its limit and beats the shaped controller
        lim = r["alpha_lim_deg"]
        if math.isfinite(lim) and math.isfinite(r["plan_T"]):
            assert r["plan_peak_deg"] <= lim + 0.05 and r["plan_T"] <= r["shaped_T"]
    assert "Offline minimum-time plans" in report and "The measured liquid in the loop" in report
    iss = summary["measurement"]["issue_scene"]  # issue 17's 45 deg scene on both renderers
    assert all(v["targets_met"] for v in iss.values() if "targets_met" in v) and "independent 45 deg with fill" in iss
    sw = summary["sweep"]  # issue 19's small sweep: the same rows serially and on 1 and 2 workers
    assert sw["identical_rows"] and sw["rows"] == 16 and (tmp_path / sw["figure"]).stat().st_size > 5_000
    assert summary["egm"]["egm_all_hold"]  # issue 20: the simulated EGM robot at 15 and 5 deg, 0 and 5 % drops
    cam = summary["closed_loop_camera"]  # issue 17's 36 cases
    assert cam["plant_holds"] == cam["cases"] and cam["camera_holds"] == cam["cases"]
    assert cam["camera_stopped"] == cam["cases"] and cam["time_ratio_max"] <= 1.1
