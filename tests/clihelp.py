"""Helpers to run the ``slosh`` command in-process and as a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass

from slosh_toolkit.cli import main


@dataclass
class Run:
    code: int
    out: str
    err: str

    def json(self) -> dict:
        return json.loads(self.out)


def slosh(capsys, *args: str) -> Run:
    """Run ``slosh ARGS`` in this process; returns exit code, stdout and stderr."""
    try:
        code = main([str(a) for a in args])
    except SystemExit as e:  # argparse usage errors and --help
        code = int(e.code or 0)
    cap = capsys.readouterr()
    return Run(code, cap.out, cap.err)


def slosh_subprocess(*args: str, cwd=None) -> Run:
    """Run the installed ``slosh`` entry point as a real process."""
    p = subprocess.run([sys.executable, "-m", "slosh_toolkit.cli", *map(str, args)], capture_output=True,
                       text=True, cwd=cwd, timeout=300)
    return Run(p.returncode, p.stdout, p.stderr)


def assert_bad_input(run: Run, *fragments: str) -> None:
    """Exit code 2, one line on stderr that contains every fragment, no traceback."""
    assert run.code == 2, (run.code, run.err)
    lines = [ln for ln in run.err.splitlines() if ln.strip()]
    assert len(lines) == 1, run.err
    assert "Traceback" not in run.err
    for f in fragments:
        assert f in lines[0], (f, lines[0])
