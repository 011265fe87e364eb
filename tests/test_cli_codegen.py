"""``slosh codegen``."""

from __future__ import annotations

from clihelp import assert_bad_input, slosh


def test_codegen_writes_sources_without_building(capsys, tmp_path):
    r = slosh(capsys, "codegen", "--out", tmp_path / "c", "--alpha-lim", "10", "--no-build", "--json")
    assert r.code == 0, r.err
    d = r.json()
    assert {"slosh_ctrl.c", "slosh_ctrl.h", "slosh_ctrl_data.c", "CMakeLists.txt", "slosh_ctrl_config.h"} <= set(d["files"])
    assert "shared" not in d
    # the HIL target's sources, and its place in the CMake project
    assert {"slosh_hil_target.c", "slosh_hil_packet.c", "slosh_hil_packet.h", "slosh_otg.c", "slosh_otg.h"} <= set(d["files"])
    # every CasADi Function registered once, in one generation context with one prefix
    c_files = {p.name: p.read_text() for p in (tmp_path / "c").glob("*.c")}
    for fn in ("slosh_ctrl_cg_data", "slosh_ctrl_cg_task", "slosh_ctrl_cg_plant"):
        defs = [n for n, t in c_files.items() if f"int {fn}(const casadi_real" in t]
        assert defs == ["slosh_ctrl_data.c"], (fn, defs)
    # and the HIL target's filter is its own library, its own generation context and prefix
    assert not [n for n, t in c_files.items() if "casadi_real" in t and n not in ("slosh_ctrl_data.c", "slosh_est_cg.c")]
    assert "slosh_ctrl_cg_" not in c_files["slosh_est_cg.c"] and "int slosh_est_cg_f5(const casadi_real" in c_files[
        "slosh_est_cg.c"]
    assert "add_executable(slosh-hil-target" in (tmp_path / "c" / "CMakeLists.txt").read_text()
    assert "#define SLOSH_CTRL_DEFAULT_CONTROLLER 1" in (tmp_path / "c" / "slosh_ctrl_config.h").read_text()  # shaped


def test_codegen_shaped_controller_default(capsys, tmp_path):
    r = slosh(capsys, "codegen", "--out", tmp_path / "s", "--alpha-lim", "5", "--controller", "shaped", "--no-build",
              "--json")
    assert r.code == 0, r.err
    assert r.json()["controller"] == "shaped"
    assert {"slosh_ref.c", "slosh_ref.h"} <= set(r.json()["files"])
    assert "#define SLOSH_CTRL_DEFAULT_CONTROLLER 1" in (tmp_path / "s" / "slosh_ctrl_config.h").read_text()


def test_codegen_bad_input(capsys, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    assert_bad_input(slosh(capsys, "codegen", "--out", f), "not a folder")
    assert_bad_input(slosh(capsys, "codegen", "--out", tmp_path / "c", "--alpha-lim", "-5"), "--alpha-lim")
    assert_bad_input(slosh(capsys, "codegen", "--out", tmp_path / "c", "--Ts", "0"), "--Ts")
    assert_bad_input(slosh(capsys, "codegen", "--out", tmp_path / "c", "--params", tmp_path / "none.json"),
                     "does not exist")
