"""Emit CasADi Functions as one C99 translation unit with CasADi's CodeGenerator.

All Functions of a library go into one file, so that CasADi's internal helpers (prefixed
``<prefix>_``) are defined once. CasADi's generated functions take ``(arg, res, iw, w, mem)``
whether they use them or not; :func:`mark_unused_parameters` adds ``(void)`` casts so that the
file compiles with ``-std=c99 -Wall -Wextra -Werror`` (CasADi issues #1875 and #2014). The
output carries CasADi's version line but no timestamp, so the same Functions give the same
bytes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

__all__ = ["EmittedFunction", "emit_casadi", "mark_unused_parameters", "renamed"]

_DEFINITION = re.compile(r"^(?P<head>(?:static |CASADI_SYMBOL_EXPORT )*[A-Za-z_][\w \*]*?\b\w+)\((?P<params>[^()]*)\) \{$",
                         re.MULTILINE)


@dataclass(frozen=True)
class EmittedFunction:
    """What the C wrapper templates need to call a generated Function.

    Attributes: ``name`` (its C symbol), ``n_in``, ``n_out``, ``sz_arg``, ``sz_res``, ``sz_iw``,
    ``sz_w`` (work sizes) and ``nnz_in``/``nnz_out`` (dense lengths of each argument).
    """

    name: str
    n_in: int
    n_out: int
    sz_arg: int
    sz_res: int
    sz_iw: int
    sz_w: int
    nnz_in: tuple[int, ...]
    nnz_out: tuple[int, ...]


def renamed(f: ca.Function, name: str) -> ca.Function:
    """The same expression graph as ``f`` under another name (the C symbol)."""
    args = f.sx_in() if f.is_a("SXFunction") else f.mx_in()
    return ca.Function(name, args, f.call(args), f.name_in(), f.name_out())


def mark_unused_parameters(code: str) -> str:
    """Insert ``(void)p;`` for every named parameter at the top of every function definition."""

    def fix(m: re.Match) -> str:
        params = m.group("params").strip()
        names = []
        if params and params != "void":
            for p in params.split(","):
                tok = re.findall(r"[A-Za-z_]\w*", p)
                if tok:
                    names.append(tok[-1])
        casts = "".join(f" (void){n};" for n in names)
        return f"{m.group('head')}({m.group('params')}) {{{casts}"

    return _DEFINITION.sub(fix, code)


def emit_casadi(functions: dict[str, ca.Function], out_dir: str | Path, basename: str,
                prefix: str) -> tuple[Path, Path, list[EmittedFunction]]:
    """Generate ``<basename>.c`` and ``<basename>.h`` holding ``functions`` (name -> Function).

    Parameters
    ----------
    functions : dict
        C symbol name -> Function; each is renamed to its key.
    out_dir : path
        Destination folder (created).
    basename : str
        File name without extension.
    prefix : str
        Prefix of CasADi's internal symbols (``<prefix>_sq`` etc.).

    Returns
    -------
    c_file, h_file, emitted
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cg = ca.CodeGenerator(f"{basename}.c", {"with_header": True, "prefix": prefix, "with_export": False})
    emitted = []
    for name, f in functions.items():
        g = renamed(f, name)
        cg.add(g)
        emitted.append(EmittedFunction(
            name=name, n_in=g.n_in(), n_out=g.n_out(), sz_arg=g.sz_arg(), sz_res=g.sz_res(),
            sz_iw=g.sz_iw(), sz_w=g.sz_w(),
            nnz_in=tuple(g.nnz_in(i) for i in range(g.n_in())),
            nnz_out=tuple(g.nnz_out(i) for i in range(g.n_out()))))
    cg.generate(str(out) + "/")
    c_file, h_file = out / f"{basename}.c", out / f"{basename}.h"
    c_file.write_text(mark_unused_parameters(c_file.read_text()))
    return c_file, h_file, emitted
