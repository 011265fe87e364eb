"""The ``slosh`` command: a thin dispatcher over :mod:`slosh_toolkit.commands`.

Contract (all commands): ``--help`` states units; ``--json`` prints one JSON object on stdout;
every number is checked against its plausible range (:mod:`slosh_toolkit.limits`) and every output
path against the inputs and the file system before any work (:mod:`slosh_toolkit.outputs`); outputs
are written to a temporary file and renamed, and a failing run removes what it wrote; bad input
exits 2 with a one-line reason on stderr and no traceback (warnings are held back and printed
after a successful run only); internal errors exit 1 (set ``SLOSH_DEBUG=1`` for the traceback).

Bad input is :class:`slosh_toolkit.errors.InputError` (exit 2); everything else is internal (exit 1,
``internal error: <class>: <reason>``), in particular :class:`slosh_toolkit.errors.RuntimeFailure`
(a generated C library that is missing or does not load, a CasADi or solver runtime failure) and
the code generator's ``BuildError``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import traceback
import warnings
from collections.abc import Sequence

from slosh_toolkit.commands import COMMANDS
from slosh_toolkit.commands.common import CommandResult
from slosh_toolkit.errors import InputError
from slosh_toolkit.outputs import check_outputs, transaction

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are one line on stderr and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="slosh",
        description="slosh-toolkit: carry open liquid containers fast without spilling. "
                    "SI units everywhere except angles given on the command line, which are degrees.",
    )
    from slosh_toolkit import __version__

    parser.add_argument("--version", action="version", version=f"slosh-toolkit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, module in COMMANDS.items():
        module.add_parser(sub)
    return parser


def _json_safe(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return _json_safe(obj.item())
    if hasattr(obj, "tolist"):
        return _json_safe(obj.tolist())
    return obj


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    io = getattr(args, "_io", None)
    inputs = io.input_paths(args) if io is not None else []
    with warnings.catch_warnings(record=True) as caught:
        try:
            check_outputs(io.outputs(args) if io is not None else [], inputs)
            with transaction(inputs):
                result: CommandResult = args.run(args)
        except InputError as e:
            print(f"slosh {args.command}: error: {_one_line(str(e))}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print(f"slosh {args.command}: interrupted", file=sys.stderr)
            return 130
        except Exception as e:  # internal error: one line, traceback on request
            if os.environ.get("SLOSH_DEBUG"):
                traceback.print_exc()
            print(f"slosh {args.command}: internal error: {e.__class__.__name__}: {_one_line(str(e))}",
                  file=sys.stderr)
            return 1
    # warnings of a successful run: one line each, after the run (a failing run prints only its reason)
    for w in {(str(w.message), w.category.__name__): None for w in caught}:
        print(f"slosh {args.command}: warning: {_one_line(w[0])} ({w[1]})", file=sys.stderr)
    if getattr(args, "json", False):
        print(json.dumps(_json_safe(result.data), allow_nan=False))
    elif result.text:
        print(result.text)
    return 0


def _one_line(msg: str) -> str:
    return " ".join(msg.split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
