"""Project layout rules: the import arrows of docs/design.md, module sizes, no sys.path hacks."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("toolkit", "identification", "codegen", "experiments")


def _modules(pkg: str):
    return sorted((ROOT / pkg).rglob("*.py"))


NS = "slosh_toolkit"
#: the installed name of each folder (pyproject.toml's package-dir)
LAYER = {"toolkit": NS, "identification": f"{NS}.identification", "codegen": f"{NS}.codegen"}


def _layer(name: str) -> str:
    """The folder an imported module lives in: toolkit, identification, codegen, experiments or ''."""
    if name == "experiments" or name.startswith("experiments."):
        return "experiments"
    for folder in ("identification", "codegen"):
        if name == LAYER[folder] or name.startswith(LAYER[folder] + "."):
            return folder
    if name == NS or name.startswith(NS + "."):
        return "toolkit"
    return ""


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_toolkit_imports_neither_identification_nor_codegen():
    for path in _modules("toolkit"):
        rel = path.relative_to(ROOT).as_posix()
        if rel == "toolkit/cli.py" or rel.startswith("toolkit/commands/"):
            continue  # the command line uses everything (lazily)
        bad = {n for n in _imports(path) if _layer(n) in ("identification", "codegen", "experiments")}
        assert not bad, f"{rel} imports {bad}"


def test_identification_uses_only_the_liquid_model():
    allowed = {f"{NS}.slosh", f"{NS}.errors", f"{NS}.logs", f"{NS}.plotting", f"{NS}.paths"}
    for path in _modules("identification"):
        used = {n for n in _imports(path) if _layer(n) == "toolkit"}
        assert used <= allowed, f"{path.name} imports {used - allowed}"
        assert not {n for n in _imports(path) if _layer(n) in ("codegen", "experiments")}


def test_codegen_does_not_import_experiments():
    for path in _modules("codegen"):
        assert not {n for n in _imports(path) if _layer(n) == "experiments"}, path.name


def test_every_import_uses_the_installed_namespace():
    """The folders are installed as slosh_toolkit (toolkit/), slosh_toolkit.identification and
    slosh_toolkit.codegen: an import of the bare folder names would load a second copy, or
    someone else's package called codegen."""
    for path in [p for pkg in (*PACKAGES, "tests") for p in _modules(pkg)]:
        bare = {n for n in _imports(path) if n.split(".")[0] in ("toolkit", "identification", "codegen")}
        assert not bare, f"{path.relative_to(ROOT)} imports {bare}"


@pytest.mark.parametrize("pkg", PACKAGES)
def test_module_sizes(pkg):
    for path in _modules(pkg):
        n = len(path.read_text().splitlines())
        assert n <= 600, f"{path.relative_to(ROOT)} has {n} lines (limit 600: split it by pipeline stage)"


def test_no_sys_path_hacks():
    for path in [*ROOT.glob("*/**/*.py")]:
        if ".venv" in path.parts or "out" in path.parts or path.name == "test_layout.py":
            continue
        text = path.read_text()
        assert "sys.path.insert" not in text and "sys.path.append" not in text, path


def test_every_document_the_code_cites_is_in_the_repository():
    """The code cites the errata and the design by their files (docs/errata.md N, docs/design.md),
    never by names a user who clones the repository cannot open."""
    import re

    for path in [p for pkg in (*PACKAGES, "tests") for p in _modules(pkg)] + sorted((ROOT / "codegen").rglob("*.[ch]")) \
            + sorted((ROOT / "codegen").rglob("*.j2")):
        text = path.read_text()
        rel = path.relative_to(ROOT)
        if path.name != "test_layout.py":
            assert not re.search(r"\bERRATA\b|(?<![\w/])DESIGN\.md", text), f"{rel} cites ERRATA or docs/design.md"
        for doc in set(re.findall(r"\bdocs/[\w.-]+\.md\b", text)):
            assert (ROOT / doc).is_file(), f"{rel} cites {doc}, which does not exist"


def test_no_experiment_imports_the_command_line():
    """experiments/ reproduces figures and tables through the library; a script that shows the
    command line runs it as a process (python -m slosh_toolkit.cli), as a user would."""
    for path in _modules("experiments"):
        bad = {n for n in _imports(path) if n in (f"{NS}.cli", f"{NS}.commands") or n.startswith(f"{NS}.commands.")}
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"
