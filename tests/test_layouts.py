"""The layouts that cross Python and C (slosh_toolkit.layouts) against the generated C and the
Python packing.

A small C probe, compiled against the generated ``slosh_ctrl.h``, prints every ``sizeof``,
``offsetof`` and layout macro; each must equal what the tables say. The Python packing
(:meth:`QCQPConfig.vector`, :meth:`QCQPData.flat` / :meth:`QCQPData.from_flat`) and the ctypes
Structures must follow the same tables.
"""

from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest

from slosh_toolkit import layouts as L
from slosh_toolkit.codegen.build import compiler
from slosh_toolkit.codegen.controller import generate_controller, layout_context
from slosh_toolkit.codegen.ctrl_binding import InfoStruct, QPStruct
from slosh_toolkit.errors import ParameterError
from slosh_toolkit.qcqp import N_CFG, QCQPConfig, QCQPData


def _probe_source() -> str:
    """C that prints ``name value`` lines for every quantity the tables fix."""
    lines = ['#include <stddef.h>', '#include <stdio.h>', '#include "slosh_ctrl.h"', "int main(void)", "{"]

    def out(name, expr):
        lines.append(f'    printf("{name} %ld\\n", (long)({expr}));')

    ctx = layout_context()
    for k, v in ctx["dims"].items():
        out(f"dim.{k}", f"SLOSH_CTRL_{k}")
    for t in ctx["arrays"]:
        out(f"{t['name']}.size", t["size_macro"])
        for f in t["fields"]:
            out(f"{t['name']}.{f['name']}.offset", f["macro"])
            out(f"{t['name']}.{f['name']}.length", f"{f['macro']}_LEN")
    for lay in L.LAYOUTS:
        if not lay.struct:
            continue
        out(f"{lay.struct}.sizeof", f"sizeof({lay.struct})")
        for f in lay.fields:
            out(f"{lay.struct}.{f.name}.offsetof", f"offsetof({lay.struct}, {f.name})")
            out(f"{lay.struct}.{f.name}.sizeof", f"sizeof((({lay.struct} *)0)->{f.name})")
    lines += ["    return 0;", "}", ""]
    return "\n".join(lines)


@pytest.fixture(scope="module")
def probe(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("layout_probe")
    generate_controller(out, compile_=False)
    (out / "probe.c").write_text(_probe_source())
    exe = out / "probe"
    subprocess.run([*compiler(), "-std=c99", "-Wall", "-Werror", "-I", str(out), str(out / "probe.c"), "-o", str(exe)],
                   check=True, capture_output=True, timeout=120)
    text = subprocess.run([str(exe)], check=True, capture_output=True, text=True, timeout=60).stdout
    return {k: int(v) for k, v in (ln.split() for ln in text.splitlines())}


def _csize(ctype: str) -> int:
    return ctypes.sizeof(ctypes.c_double if ctype == "double" else ctypes.c_int)


def test_c_macros_equal_the_tables(probe):
    for k in ("NQ", "NA", "NX", "NP", "NPRM", "NELL", "NCOEFF", "NCON"):
        assert probe[f"dim.{k}"] == getattr(L, k), k
    for lay in L.LAYOUTS:
        if not all(f.ctype == "double" for f in lay.fields):
            continue
        assert probe[f"{lay.name}.size"] == lay.size, lay.name
        k = 0
        for f in lay.fields:
            assert probe[f"{lay.name}.{f.name}.offset"] == k, (lay.name, f.name)
            assert probe[f"{lay.name}.{f.name}.length"] == f.length, (lay.name, f.name)
            k += f.length


def test_c_structs_equal_the_tables_and_ctypes(probe):
    for lay, cls in ((L.QP, QPStruct), (L.INFO, InfoStruct)):
        assert probe[f"{lay.struct}.sizeof"] == ctypes.sizeof(cls), lay.struct
        for f in lay.fields:
            assert probe[f"{lay.struct}.{f.name}.offsetof"] == getattr(cls, f.name).offset, (lay.struct, f.name)
            assert probe[f"{lay.struct}.{f.name}.sizeof"] == f.length * _csize(f.ctype), (lay.struct, f.name)
    assert probe["slosh_ctrl_qp.sizeof"] == L.QP.size * 8  # a flat array of doubles, no padding


def test_config_vector_follows_the_table():
    cfg = QCQPConfig()
    v = cfg.vector()
    assert v.shape == (N_CFG,) == (L.CFG.size,)
    u = L.CFG.unpack(v)
    assert u["Ts"][0] == cfg.Ts and u["alpha_lim"][0] == cfg.alpha_lim
    np.testing.assert_array_equal(u["qdd_max"], cfg.qdd_max)
    np.testing.assert_array_equal(u["q_min"], cfg.limits.q_min)
    np.testing.assert_array_equal(u["qd_max"], cfg.limits.qd_max)
    np.testing.assert_array_equal(np.r_[u["kp_o"], u["kd_o"]], cfg.orientation_gains())
    np.testing.assert_array_equal(L.CFG.pack(u), v)


def test_qp_packing_round_trips():
    rng = np.random.default_rng(14)
    v = rng.normal(size=L.QP.size)
    d = QCQPData.from_flat(v)
    np.testing.assert_array_equal(d.flat(), v)
    assert d.M.shape == (L.NQ, L.NA)
    for f in L.QP.fields:
        got = d.M.T.ravel() if f.name == "M" else getattr(d, f.name)
        np.testing.assert_array_equal(got, v[L.QP.slice(f.name)])
    s = QPStruct()
    np.frombuffer(s, dtype=np.float64)[:] = v
    np.testing.assert_array_equal(np.asarray(s.M), v[L.QP.slice("M")])
    np.testing.assert_array_equal(np.asarray(s.ell), v[L.QP.slice("ell")])


def test_bad_sizes_are_refused_with_the_quantity_named():
    with pytest.raises(ParameterError, match=f"{L.QP.size} numbers"):
        QCQPData.from_flat(np.zeros(L.QP.size - 1))
    with pytest.raises(ParameterError, match="qdd_max"):
        L.CFG.pack({**L.CFG.unpack(QCQPConfig().vector()), "qdd_max": np.zeros(L.NQ + 1)})
    with pytest.raises(ParameterError, match="nope"):
        L.QP.offset("nope")
