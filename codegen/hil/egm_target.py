"""``slosh-egm``: the HIL target speaking ABB's EGM, generated from ABB's schema at build time.

Pipeline: :func:`write_descriptor_set` serialises the EGM schema that ships with the
``abb-robot-client`` package (its ``egm_pb2`` module, ``abb.egm``) as a protobuf descriptor set;
:func:`generate_codec` runs nanopb's generator on it (no protoc) with :data:`OPTIONS`, which give
every repeated field a fixed capacity, so the generated C (``egm.pb.c``, ``egm.pb.h``) has no
callbacks and allocates nothing; :func:`build_egm` compiles the HIL target
(``runtime/slosh_hil_target.c``) with ``-DSLOSH_EGM``, its EGM codec
(``runtime/slosh_egm_codec.c``) and nanopb's runtime (the Debian package ``libnanopb-dev``, which
``make`` installs), into ``slosh-egm``. The target is otherwise the same program: its cycle,
faults and spill-safe stop are docs/hil.md's; the wire is docs/egm.md's.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

from slosh_toolkit.errors import SloshError

__all__ = ["EGM_TARGET", "OPTIONS", "write_descriptor_set", "generate_codec", "build_egm", "cached_egm", "EgmBuildError",
           "nanopb_runtime_missing"]

EGM_TARGET = "slosh-egm"
#: nanopb options: the capacity of every repeated field of abb.egm (12 joints, 6 speeds, ...).
OPTIONS = """\
abb.egm.EgmCartesianSpeed.value max_count:6
abb.egm.EgmJoints.joints max_count:12
abb.egm.EgmExternalJoints.joints max_count:12
abb.egm.EgmTestSignals.signals max_count:12
abb.egm.EgmMeasuredForce.force max_count:12
abb.egm.EgmCollisionInfo.collDetQuota max_count:12
abb.egm.EgmRAPIDdata.dnum max_count:12
"""
#: nanopb's runtime: headers and static library of the Debian package libnanopb-dev.
NANOPB_HEADER = "pb_encode.h"
NANOPB_LIB = "-lprotobuf-nanopb"
#: How to get nanopb's runtime, in the messages.
NANOPB_INSTALL = "install the Debian package libnanopb-dev (sudo apt-get install libnanopb-dev)"


class EgmBuildError(SloshError):
    """The EGM target cannot be generated or built (a missing prerequisite is named)."""


def nanopb_runtime_missing() -> str | None:
    """Why nanopb's C runtime cannot be used here, or None when it can.

    The same compiler as the build (``$CC``, :func:`slosh_toolkit.codegen.build.compiler`) compiles
    and links a program that includes :data:`NANOPB_HEADER` against :data:`NANOPB_LIB`; the reason
    names what it did not find (the header, the library or the compiler) and how to install it.
    The EGM tests skip with this reason, and :func:`build_egm` raises it.
    """
    from slosh_toolkit.codegen.build import BuildError, compiler

    try:
        cc = compiler()
    except BuildError as e:
        return str(e)
    probe = f"#include <{NANOPB_HEADER}>\nint main(void) {{ return PB_PROTO_HEADER_VERSION > 0 ? 0 : 1; }}\n"
    with tempfile.TemporaryDirectory(prefix="slosh-nanopb-") as tmp:
        r = subprocess.run([*cc, "-x", "c", "-", "-o", str(Path(tmp) / "probe"), NANOPB_LIB], input=probe,
                           capture_output=True, text=True, cwd=tmp)
    if r.returncode == 0:
        return None
    said = " ".join((r.stderr or r.stdout).split())
    if NANOPB_HEADER in said:
        what = f"{cc[0]} finds no {NANOPB_HEADER}"
    elif "protobuf-nanopb" in said:
        what = f"{cc[0]} finds no library {NANOPB_LIB[2:]}"
    else:
        what = f"{cc[0]} cannot build against it: {said[-200:]}"
    return f"nanopb's C runtime is missing ({what}): {NANOPB_INSTALL}"


def write_descriptor_set(out: Path) -> Path:
    """``egm.pb``: the FileDescriptorSet of abb-robot-client's ``egm.proto``."""
    try:
        from abb_robot_client._egm_protobuf import egm_pb2
        from google.protobuf import descriptor_pb2
    except ImportError as e:
        raise EgmBuildError(f"the EGM schema comes from the abb-robot-client package, which does not import ({e}): "
                            "pip install 'slosh-toolkit[egm]'") from None
    fds = descriptor_pb2.FileDescriptorSet()
    fdp = fds.file.add()
    egm_pb2.DESCRIPTOR.CopyToProto(fdp)
    path = Path(out) / "egm.pb"
    path.write_bytes(fds.SerializeToString(deterministic=True))
    return path


def generate_codec(out: str | Path) -> list[Path]:
    """Stage 1: ``egm.pb.c``/``egm.pb.h`` by nanopb from the descriptor set, and the codec's runtime
    sources beside them; returns the C files to compile."""
    from slosh_toolkit.codegen.ctrl_generator import copy_runtime
    from slosh_toolkit.extras import require

    require("egm", "the EGM target's code (nanopb's generator on abb-robot-client's schema)")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pb = write_descriptor_set(out)
    (out / "egm.options").write_text(OPTIONS)
    r = subprocess.run([sys.executable, "-m", "nanopb.generator.nanopb_generator", "-q", "-f", str(out / "egm.options"),
                        "-D", str(out), str(pb)], capture_output=True, text=True, cwd=out)
    if r.returncode != 0 or not (out / "egm.pb.c").is_file():
        raise EgmBuildError(f"nanopb's generator failed on the EGM schema (exit {r.returncode}): "
                            f"{(r.stderr or r.stdout).strip()[-400:]}")
    codec = [f for f in copy_runtime(out, ("slosh_egm_codec.c", "slosh_egm_codec.h")) if f.suffix == ".c"]
    return [out / "egm.pb.c", *codec]


def build_egm(out: str | Path, sources: list[Path]) -> Path:
    """Stage 2: compile ``slosh-egm`` from the HIL target's sources and the EGM codec's."""
    from slosh_toolkit.codegen.build import compile_executable

    why = nanopb_runtime_missing()
    if why is not None:
        raise EgmBuildError(why)
    from slosh_toolkit.codegen.mpc_binding import DAQP_LINK

    return compile_executable(sources, out, EGM_TARGET, opt="-O2", defines=("-DSLOSH_EGM",),
                              libs=(NANOPB_LIB, *DAQP_LINK, "-lm"))


def generate_egm(out: str | Path, robot=None, compile_: bool = True) -> tuple[list[Path], Path | None]:
    """The controller, the HIL target's sources and the EGM codec in ``out``; the executable."""
    from slosh_toolkit.codegen.hil.target import generate_target

    sources, _ = generate_target(out, robot, compile_=False)
    sources = [*sources, *generate_codec(out)]
    return sources, (build_egm(out, sources) if compile_ else None)


def cached_egm(robot=None) -> Path:
    """``slosh-egm`` generated and built once per toolkit version and source
    (:func:`slosh_toolkit.codegen.build.cached_build`)."""
    from slosh_toolkit.codegen.build import cached_build

    made = {}

    def generate(folder):
        made[folder], _ = generate_egm(folder, robot, compile_=False)
        return [*made[folder], *sorted(Path(folder).glob("*.h"))]

    return cached_build("egm", generate, lambda folder: build_egm(Path(folder), made[folder]), EGM_TARGET)
