"""The wheel installs one import namespace of its own (slosh_toolkit) and coexists with other packages.

A user who already has a package called ``codegen`` (one exists on the package index) keeps it: the
project's folders are installed as ``slosh_toolkit``, ``slosh_toolkit.identification`` and
``slosh_toolkit.codegen`` (pyproject.toml), and ``experiments`` is not installed.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _copy_sources(dest: Path) -> None:
    """The files a wheel is built from (no build/ or egg-info left in the checkout)."""
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, dest / name)
    for folder in ("toolkit", "identification", "codegen", "experiments"):
        shutil.copytree(ROOT / folder, dest / folder, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src")
    _copy_sources(src)
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                        "-w", str(out), str(src)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    (whl,) = out.glob("slosh_toolkit-*.whl")
    return whl


def test_wheel_holds_one_namespace_without_experiments(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"slosh_toolkit"}
    for must in ("slosh_toolkit/codegen/templates/slosh_ctrl.h.j2", "slosh_toolkit/codegen/runtime/slosh_ctrl.c",
                 "slosh_toolkit/identification/data/example_free_decay_1.csv", "slosh_toolkit/cli.py"):
        assert must in names, must
    assert not any("experiments" in n for n in names)


def test_installed_beside_a_package_called_codegen(wheel, tmp_path):
    env = tmp_path / "env"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True, timeout=120)
    py = env / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    # the dependencies come from this environment's site-packages (a path only: its .pth files,
    # among them the editable install of this checkout, are not processed)
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    other = site / "codegen"
    other.mkdir()
    (other / "__init__.py").write_text("WHO = 'someone else'\n")
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(wheel)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    clean = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    probe = ("import codegen, slosh_toolkit.codegen.api, slosh_toolkit.identification.forced\n"
             "assert codegen.WHO == 'someone else'\n"
             "import importlib.util as u\n"
             "assert u.find_spec('experiments') is None and u.find_spec('toolkit') is None\n"
             "print(slosh_toolkit.codegen.api.__file__)")
    r = subprocess.run([str(py), "-c", probe], capture_output=True, text=True, cwd=tmp_path, env=clean, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    assert str(env) in r.stdout
    r = subprocess.run([str(env / "bin" / "slosh"), "params", "--radius", "0.049", "--fill", "0.08", "--json"],
                       capture_output=True, text=True, cwd=tmp_path, env=clean, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert '"wn"' in r.stdout
