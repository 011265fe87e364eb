"""``slosh demo``: the main job on built-in defaults, writing a report with figures."""

from __future__ import annotations

import argparse

from slosh_toolkit.commands.common import CommandResult, add_json_flag, declare_io


def add_parser(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="run every capability on built-in defaults and write OUT/report.md with figures",
        description="Run the toolkit's main job on built-in defaults (the thesis's containers and motions) "
                    "and write OUT/report.md with its figures and the configuration of every step.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--out", default="out", help="output folder")
    p.add_argument("--real-data", metavar="DIR",
                   help="folder of the real Bologna recordings (default: $SLOSH_REAL_DATA; skipped if unset)")
    add_json_flag(p)
    declare_io(p, inputs=("real_data",), dirs=("out",))
    p.set_defaults(run=run)


NOT_A_CHECKOUT = "slosh demo runs from a checkout of the repository: make demo"


def _checkout():
    """The checkout holding ``experiments/`` (the current folder, or the one the package is
    installed from in editable mode), or ``None``."""
    from pathlib import Path

    import slosh_toolkit

    for root in (Path.cwd(), Path(slosh_toolkit.__file__).resolve().parents[1]):
        if (root / "experiments" / "demo.py").is_file() and (root / "pyproject.toml").is_file():
            return root
    return None


def load_demo():
    """The module ``experiments.demo``, which exists only in a checkout of the repository.

    Imported as it is when ``experiments`` is importable; else loaded from the checkout of
    :func:`_checkout` (the package ``experiments`` registered from its folder, no change to
    ``sys.path``).

    Raises
    ------
    InputError
        Not run from a checkout (``experiments`` is not installed with the package).
    """
    import importlib
    import importlib.util
    import sys

    from slosh_toolkit.errors import InputError

    try:
        return importlib.import_module("experiments.demo")
    except ModuleNotFoundError as e:
        if e.name not in ("experiments", "experiments.demo"):
            raise
    root = _checkout()
    if root is None:
        raise InputError(NOT_A_CHECKOUT)
    folder = root / "experiments"
    spec = importlib.util.spec_from_file_location("experiments", folder / "__init__.py",
                                                  submodule_search_locations=[str(folder)])
    pkg = importlib.util.module_from_spec(spec)
    sys.modules["experiments"] = pkg
    try:
        spec.loader.exec_module(pkg)
        return importlib.import_module("experiments.demo")
    except BaseException:
        sys.modules.pop("experiments", None)
        raise


def run(args) -> CommandResult:
    from slosh_toolkit.errors import InputError

    demo = load_demo()
    DemoConfig, run_demo = demo.DemoConfig, demo.run_demo

    if args.real_data is not None:
        from pathlib import Path

        if not Path(args.real_data).is_dir():
            raise InputError(f"--real-data {args.real_data!r} is not a folder")
    summary = run_demo(DemoConfig(out=args.out, real_data=args.real_data))
    short = {"report": summary["report"], "elapsed_s": summary["elapsed_s"]}
    return CommandResult(short, f"report written to {summary['report']} ({summary['elapsed_s']:.1f} s)")
