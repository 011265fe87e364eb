"""The demo writes a report whose every figure exists and whose numbers are the run's; it is a
table of experiments looped over, quick by default and full with ``--full``, and a step whose
extra is missing is skipped with a section naming it."""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass

import pytest

from clihelp import slosh
from slosh_toolkit.experiments.demo_steps import STEPS, DemoConfig, run_demo
from slosh_toolkit.experiments.experiment import Experiment
from slosh_toolkit.experiments.report import Section


def _figures_exist(folder, report: str) -> list[str]:
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert figures
    for f in figures:
        assert (folder / f).stat().st_size > 5_000, f
    return figures


@pytest.mark.slow  # about 20 minutes: the whole reproduction (CI runs the slow tests too)
def test_full_demo_writes_report_with_figures(tmp_path, monkeypatch):
    monkeypatch.delenv("SLOSH_REAL_DATA", raising=False)
    summary = run_demo(DemoConfig(out=str(tmp_path), accuracy_runs=2, bench_instances=200, real_forced=False,
                                  full=True))
    report = (tmp_path / "report.md").read_text()
    _figures_exist(tmp_path, report)
    assert "Full reproduction" in report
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
    assert "On-line events" in report
    eb = summary["engine_benchmark"]  # the C engine: the same rows serially, on the workers, on the Python engine
    assert eb["rows_identical"] and eb["python_identical"] and all(r["same"] for r in eb["single"])
    assert summary["robustness_map"]["errors"] == 0 and summary["robustness_map"]["runs"] >= 10_000
    for r in summary["mpc_realtime"]["rows"]:  # the HIL target's C MPC moves as the Python one, within the limit,
        # where the real-time run kept its deadlines (a loaded machine's misses are not the code's; the same
        # comparison in lockstep, free of the load: tests/test_mpc_c.py)
        assert r["c_cycles"] > 0 and r["c_failures"] == 0
        if r["deadline_misses"] == 0:
            assert r["c_peak_deg"] <= r["alpha_lim_deg"] + 0.05 and abs(r["c_T"] - r["python_T"]) <= 3 * 0.004
    for r in summary["online_frontier"]:  # every stop comes to rest within the limit, where the motion stops at all
        if math.isfinite(r["motion_time"]):
            assert math.isfinite(r["stop_after"]) and r["stop_peak_deg"] <= r["alpha_lim_deg"] + 0.05
    iss = summary["measurement"]["issue_scene"]  # the oblique 45 deg scene (the analytic renderer)
    assert all(v["targets_met"] for v in iss.values() if "targets_met" in v) and "analytic 45 deg with fill" in iss
    sw = summary["sweep"]  # the small sweep: the same rows serially and on 1 and 2 workers
    assert sw["identical_rows"] and sw["rows"] == 16 and (tmp_path / sw["figure"]).stat().st_size > 5_000
    assert summary["egm"]["egm_all_hold"]  # the simulated EGM robot at 15 and 5 deg, 0 and 5 % drops
    cam = summary["closed_loop_camera"]  # the camera loop's 36 cases
    assert cam["plant_holds"] == cam["cases"] and cam["camera_holds"] == cam["cases"]
    assert cam["camera_stopped"] == cam["cases"] and cam["time_ratio_max"] <= 1.1
    assert "HIL camera feedback under CPU overload" in report and summary["hil_overload"]["groups"]


@pytest.mark.slow  # about 5 minutes: one short pass through each capability (make demo)
def test_quick_demo_writes_a_section_per_step(tmp_path, monkeypatch):
    monkeypatch.delenv("SLOSH_REAL_DATA", raising=False)
    summary = run_demo(DemoConfig(out=str(tmp_path)))
    report = (tmp_path / "report.md").read_text()
    _figures_exist(tmp_path, report)
    assert "Quick demo" in report and "`slosh demo --full`" in report
    titles = re.findall(r"^## (.+)$", report, flags=re.M)[1:]  # after the contents
    quick = [s for s in STEPS if not s.full_only]
    ran = [s for s in quick if not s.needs_real_data]
    for s in ran:
        assert s.summary_key in summary or s.summary_key in summary["skipped"], s.name
    assert len(titles) == len(ran) + 1  # and one section for the real recordings, skipped
    assert "hil_overload" not in summary and "identify_forced_real" not in summary
    assert summary["sweep"]["rows"] == 4 if "sweep" in summary else summary["skipped"]["sweep"] == ["sweep"]
    assert len(summary["closed_loop_camera"]["rows"]) == 1
    assert sum(summary["step_seconds"].values()) <= summary["elapsed_s"]


def _fake(name: str, **kw) -> Experiment:
    """A step that runs at once: it records what it saw of the context, its section names it."""

    @dataclass(frozen=True)
    class FakeConfig:
        size: int = 1

    def run(cfg, out, context):
        context.setdefault("seen", []).append(name)
        return {"size": cfg.size, "before": list(context["seen"][:-1]), "full": context["full"]}

    return Experiment(name=name, title=f"fake step {name}", config=FakeConfig(), quick=FakeConfig(size=0), run=run,
                      section=lambda res, figures: Section(f"Section of {name}").text(f"size {res['size']}"), **kw)


def test_a_step_whose_extra_is_missing_is_skipped_and_named(tmp_path, monkeypatch, capsys):
    from slosh_toolkit import extras
    from slosh_toolkit.experiments import sweep_demo

    monkeypatch.setattr(extras, "available", lambda extra: extra != "sweep")
    summary = run_demo(DemoConfig(out=str(tmp_path)), steps=(sweep_demo.EXPERIMENT, _fake("after")))
    report = (tmp_path / "report.md").read_text()
    text = "Skipped: this step needs the extra 'sweep' (pip install 'slosh-toolkit[sweep]')."
    assert f"## Sweeps (`slosh sweep`)\n\n{text}" in report
    assert text in capsys.readouterr().out
    assert summary["skipped"] == {"sweep": ["sweep"]} and "sweep" not in summary
    assert not (tmp_path / "sweep").exists() and not (tmp_path / "sweep_demo.config.json").exists()
    assert summary["after"]["size"] == 0  # the later steps still run


def test_the_demo_loops_over_a_table_of_steps(tmp_path, monkeypatch):
    monkeypatch.delenv("SLOSH_REAL_DATA", raising=False)
    steps = (_fake("a"), _fake("b", key="bee"), _fake("full", full_only=True), _fake("real", needs_real_data=True),
             _fake("real2", needs_real_data=True), _fake("off", adapt=lambda cfg, context: None),
             _fake("sys", unavailable=lambda: "it needs libfoo (apt-get install libfoo-dev)."))
    quick = run_demo(DemoConfig(out=str(tmp_path / "q")), steps=steps)
    assert quick["a"] == {"size": 0, "before": [], "full": False}
    assert quick["bee"]["before"] == ["a"]  # a later step sees what the earlier ones left in the context
    assert not {"full", "real", "real2", "off", "sys"} & set(quick)
    assert quick["skipped"] == {"sys": "it needs libfoo (apt-get install libfoo-dev)."}
    report = (tmp_path / "q" / "report.md").read_text()
    assert "## fake step sys\n\nSkipped: it needs libfoo (apt-get install libfoo-dev)." in report
    assert report.count("Skipped: the recordings are not part of the repository") == 1  # one section for both
    assert "Section of full" not in report and "Quick demo" in report
    assert json.loads((tmp_path / "q" / "a.config.json").read_text()) == {"size": 0}
    full = run_demo(DemoConfig(out=str(tmp_path / "f"), full=True), steps=steps)
    assert full["a"]["size"] == 1 and full["full"]["before"] == ["a", "b"]
    assert "Full reproduction" in (tmp_path / "f" / "report.md").read_text()


def test_every_step_is_declared_once_with_known_extras():
    from slosh_toolkit.extras import EXTRAS

    keys = [s.summary_key for s in STEPS]
    assert len(set(keys)) == len(keys)
    assert all(set(s.extras) <= set(EXTRAS) for s in STEPS)
    assert {s.name: s.extras for s in STEPS if s.extras} == {
        "offline_frontier": ("bench",), "sweep_demo": ("sweep",), "engine_benchmark": ("sweep",), "egm_demo": ("egm",)}
    assert [s.name for s in STEPS if s.full_only] == ["hil_overload", "identify_forced_real"]


def test_demo_help_mentions_full(capsys):
    r = slosh(capsys, "demo", "--help")
    assert r.code == 0 and "--full" in r.out and "full reproduction" in r.out and "--real-data" in r.out


def test_demo_config_checks_its_numbers():
    from slosh_toolkit.errors import ParameterError

    with pytest.raises(ParameterError, match="accuracy_runs"):
        DemoConfig(accuracy_runs=-1)
    with pytest.raises(ParameterError, match="bench_instances"):
        DemoConfig(bench_instances=0)


def test_the_solver_benchmark_step_leaves_out_the_peers_of_a_missing_extra(monkeypatch):
    from slosh_toolkit import extras
    from slosh_toolkit.experiments import solver_benchmark as sb

    monkeypatch.setattr(extras, "available", lambda extra: extra != "bench")
    quick = sb.EXPERIMENT.adapt(sb.EXPERIMENT.demo_config(False), {"full": False, "options": DemoConfig()})
    full = sb.EXPERIMENT.adapt(sb.EXPERIMENT.demo_config(True), {"full": True, "options": DemoConfig()})
    assert (quick.instances, full.instances) == (500, 10000)
    assert not set(sb.BENCH_PEERS) & set(quick.peers) and "ipopt" in quick.peers
