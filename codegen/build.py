"""Compile generated C into a shared and a static library with the system C compiler.

The compiler is ``$CC`` (default ``cc``); the flags are strict C99 with every warning an error.
A :class:`BuildError` carries the compiler's own message.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from slosh_toolkit.errors import SloshError

__all__ = ["BuildError", "Libraries", "STRICT_FLAGS", "compile_libraries", "compile_executable", "compiler",
           "cache_root", "cached_build"]

STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")


class BuildError(SloshError):
    """The C compiler or archiver failed."""


@dataclass(frozen=True)
class Libraries:
    """Attributes: ``shared`` (.so) and ``static`` (.a) paths, and the ``sources`` compiled."""

    shared: Path
    static: Path
    sources: tuple[Path, ...]


def compiler() -> list[str]:
    """The C compiler command, from ``$CC`` or ``cc``."""
    cc = shlex.split(os.environ.get("CC", "cc"))
    if shutil.which(cc[0]) is None:
        raise BuildError(f"no C compiler: {cc[0]!r} is not on PATH (set CC)")
    return cc


def _run(cmd: list[str], cwd: Path) -> None:
    p = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if p.returncode != 0:
        raise BuildError(f"{' '.join(cmd)} failed:\n{p.stderr.strip() or p.stdout.strip()}")


def compile_libraries(sources: list[Path], out_dir: str | Path, name: str, opt: str = "-O2",
                      extra_flags: tuple[str, ...] = (), libs: tuple[str, ...] = ("-lm",)) -> Libraries:
    """Build ``lib<name>.so`` and ``lib<name>.a`` from ``sources`` in ``out_dir`` (the shared one
    linked with ``libs``)."""
    out = Path(out_dir).resolve()  # the compiler runs in out_dir: every path absolute
    sources = [Path(s).resolve() for s in sources]
    cc = compiler()
    flags = [*STRICT_FLAGS, opt, "-fPIC", *extra_flags]
    objs = []
    for src in sources:
        obj = out / (Path(src).stem + ".o")
        _run([*cc, *flags, "-c", str(src), "-o", str(obj)], out)
        objs.append(obj)
    shared = out / f"lib{name}.so"
    _run([*cc, "-shared", *[str(o) for o in objs], "-o", str(shared), *libs], out)
    static = out / f"lib{name}.a"
    if static.exists():
        static.unlink()
    ar = os.environ.get("AR", "ar")
    _run([ar, "rcs", str(static), *[str(o) for o in objs]], out)
    for o in objs:
        o.unlink()
    return Libraries(shared=shared, static=static, sources=tuple(Path(s) for s in sources))


def compile_executable(sources: list[Path], out_dir: str | Path, name: str, opt: str = "-O2",
                       extra_flags: tuple[str, ...] = (), libs: tuple[str, ...] = ("-lm",),
                       defines: tuple[str, ...] = ()) -> Path:
    """Build the executable ``name`` from ``sources`` (strict C99 flags) in ``out_dir``."""
    out = Path(out_dir).resolve()
    sources = [Path(s).resolve() for s in sources]
    cc = compiler()
    exe = out / name
    _run([*cc, *STRICT_FLAGS, opt, *extra_flags, *defines, "-I", str(out), *[str(s) for s in sources], "-o", str(exe),
          *libs], out)
    return exe


def cache_root() -> Path:
    """The folder of generated, built libraries (``$SLOSH_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/slosh-toolkit``)."""
    root = os.environ.get("SLOSH_CACHE_DIR")
    if root:
        return Path(root)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "slosh-toolkit"


def cached_build(kind: str, generate, build, library: str) -> Path:
    """Generate sources, and build them only if this toolkit version has not built the same
    sources before; returns the cached library ``library``.

    ``generate(folder)`` writes the sources and returns the files whose bytes identify them;
    ``build(folder)`` compiles them in that folder. A concurrent process that wins the race to
    the cache folder is left alone and its copy used.
    """
    import hashlib
    import tempfile

    from slosh_toolkit import __version__

    probe = Path(tempfile.mkdtemp(prefix=f"slosh-{kind}-"))
    files = generate(probe)
    digest = hashlib.sha256(b"".join(Path(f).read_bytes() for f in files)).hexdigest()[:16]
    dest = cache_root() / f"{kind}-{__version__}-{digest}"
    lib = dest / library
    if not lib.exists():
        build(probe)
        dest.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.replace(probe, dest)
        except OSError:  # another process won the race: use its copy
            pass
    shutil.rmtree(probe, ignore_errors=True)
    return lib
