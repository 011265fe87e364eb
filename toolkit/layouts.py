"""The layouts that cross Python and C, declared once.

Each :class:`Layout` is a table of :class:`Field` (name, length, unit, meaning) in memory
order. The generated C header (``slosh_ctrl.h``: offset and size macros and the structs), the
ctypes Structures of :mod:`slosh_toolkit.codegen.ctrl_binding` and the Python packing
(:meth:`slosh_toolkit.qcqp.QCQPConfig.vector`, :meth:`slosh_toolkit.qcqp.QCQPData.flat`) are
all built from these tables, so reordering a field moves it everywhere at once
(tests/test_layouts.py compiles a C probe and checks every ``sizeof``, ``offsetof`` and macro).

Layouts
-------
``CFG``
    The configuration vector ``cfg`` of ``slosh_ctrl_init`` (doubles).
``QP``
    The problem data of one step, the C struct ``slosh_ctrl_qp`` (doubles).
``INFO``
    The solver's report, the C struct ``slosh_ctrl_info`` (ints, then doubles).
``IN``
    The inputs of one step (q, qd, dp, xref, xdref) as the C step stores them (doubles).
``BENCH_IN``, ``BENCH_OUT``
    One record of the C-loop benchmark's instance and result files (doubles).

Dimensions come from the robot model (:data:`NQ`, the joints of
:class:`slosh_toolkit.robot.JointLimits`) and from the formulation (:data:`NA` free task
coordinates, :data:`NX` task coordinates, :data:`NELL` ellipse numbers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slosh_toolkit.errors import ParameterError
from slosh_toolkit.robot import JointLimits

__all__ = ["Field", "Layout", "NQ", "NA", "NX", "NP", "NPRM", "NELL", "NCOEFF", "NCON", "CFG", "QP", "INFO", "IN",
           "BENCH_IN", "BENCH_OUT", "LAYOUTS"]

NQ = len(JointLimits().q_min)  # joints of the robot model
NA = 4  # decision variables: task accelerations of x, y, z, oz0
NX = 6  # task coordinates x, y, z, oz0, oy, oz1
NP = 4  # pendulum deviation dtheta, dtheta_dot, dphi, dphi_dot
NPRM = 3  # liquid parameters wn, xi, g
NELL = 5  # spill ellipse p2, t2, xc, yc, r2
NCOEFF = 6  # spill coefficients t0, t1, t2, p0, p1, p2
NCON = 2 * NA + 2 * NQ + 1  # inequality constraints: box rows, joint rows, the spill ellipse

_CTYPES = ("double", "int")


@dataclass(frozen=True)
class Field:
    """One field of a layout.

    Attributes
    ----------
    name : str
        Its name (C member or Python attribute).
    length : int
        Number of elements (1: a scalar).
    unit : str
        SI unit of its elements (``-`` for none).
    meaning : str
        One-line description.
    ctype : str
        ``double`` or ``int``.
    """

    name: str
    length: int
    unit: str
    meaning: str
    ctype: str = "double"

    def __post_init__(self) -> None:
        if self.length < 1:
            raise ParameterError(f"field {self.name}: length must be at least 1, got {self.length}")
        if self.ctype not in _CTYPES:
            raise ParameterError(f"field {self.name}: ctype must be one of {_CTYPES}, got {self.ctype!r}")


@dataclass(frozen=True)
class Layout:
    """A table of fields in memory order.

    Attributes
    ----------
    name : str
        Short name (the macro infix: ``SLOSH_CTRL_<NAME>_<FIELD>``).
    struct : str
        The C struct's name, or ``""`` for a plain array of doubles.
    meaning : str
        One-line description.
    fields : tuple of Field
    """

    name: str
    struct: str
    meaning: str
    fields: tuple[Field, ...]

    @property
    def size(self) -> int:
        """Total number of elements."""
        return sum(f.length for f in self.fields)

    def offset(self, name: str) -> int:
        """Element offset of the field ``name`` (counted in elements, not bytes)."""
        k = 0
        for f in self.fields:
            if f.name == name:
                return k
            k += f.length
        raise ParameterError(f"layout {self.name} has no field {name!r}")

    def field(self, name: str) -> Field:
        """The :class:`Field` called ``name``."""
        for f in self.fields:
            if f.name == name:
                return f
        raise ParameterError(f"layout {self.name} has no field {name!r}")

    def slice(self, name: str) -> slice:
        """The elements of field ``name`` in a flat vector."""
        k = self.offset(name)
        return slice(k, k + self.field(name).length)

    def pack(self, values: dict) -> np.ndarray:
        """The flat vector (float) of ``values`` (field name -> scalar or array of its length)."""
        parts = []
        for f in self.fields:
            if f.name not in values:
                raise ParameterError(f"layout {self.name}: no value for field {f.name!r}")
            v = np.asarray(values[f.name], dtype=float).ravel()
            if v.size != f.length:
                raise ParameterError(f"layout {self.name}: field {f.name} needs {f.length} numbers, got {v.size}")
            parts.append(v)
        return np.concatenate(parts)

    def unpack(self, v) -> dict:
        """Inverse of :meth:`pack`: field name -> array copy (length 1 fields too)."""
        v = np.asarray(v, dtype=float)
        if v.shape != (self.size,):
            raise ParameterError(f"a flat {self.name} has {self.size} numbers, got shape {v.shape}")
        return {f.name: v[self.slice(f.name)].copy() for f in self.fields}

    def macro(self, name: str, prefix: str = "SLOSH_CTRL") -> str:
        """The C macro of field ``name``'s offset (``<prefix>_<NAME>_<FIELD>``)."""
        return f"{prefix}_{self.name.upper()}_{name.upper()}"


CFG = Layout("cfg", "", "configuration vector of slosh_ctrl_init (slosh_toolkit.qcqp.QCQPConfig.vector)", (
    Field("Ts", 1, "s", "period of the QCQP"),
    Field("alpha_lim", 1, "rad", "sloshing limit (inf: no spill constraint)"),
    Field("xd_max", NA, "m/s, rad/s", "task speed limits of x, y, z, oz0"),
    Field("xdd_max", NA, "m/s^2, rad/s^2", "task acceleration limits"),
    Field("qdd_max", NQ, "rad/s^2", "joint acceleration limits used for braking"),
    Field("q_min", NQ, "rad", "lower joint limits"),
    Field("q_max", NQ, "rad", "upper joint limits"),
    Field("qd_max", NQ, "rad/s", "joint speed limits"),
    Field("wp", NA, "1/m^2", "position weights Qp of the tracking cost"),
    Field("wv", NA, "s^2/m^2", "velocity weights Qv of the tracking cost"),
    Field("kp_o", 1, "1/s^2", "orientation law's position gain"),
    Field("kd_o", 1, "1/s", "orientation law's velocity gain"),
))

QP = Layout("qp", "slosh_ctrl_qp", "problem data of one step (slosh_toolkit.qcqp.QCQPData.flat)", (
    Field("h", NA, "-", "diagonal Hessian of the cost (normalised by the solver)"),
    Field("g", NA, "-", "linear term of the cost"),
    Field("lb", NA, "m/s^2, rad/s^2", "lower box of the task accelerations a"),
    Field("ub", NA, "m/s^2, rad/s^2", "upper box of the task accelerations a"),
    Field("M", NQ * NA, "-", "joint rows u = M a + u0, 6x4 column-major"),
    Field("u0", NQ, "rad/s^2", "joint acceleration at a = 0"),
    Field("ulo", NQ, "rad/s^2", "lower joint rows (ulo <= M a)"),
    Field("uhi", NQ, "rad/s^2", "upper joint rows (M a <= uhi)"),
    Field("ell", NELL, "-, -, m/s^2, m/s^2, rad^2", "spill ellipse p2, t2, xc, yc, r2"),
))

INFO = Layout("info", "slosh_ctrl_info", "the solver's report of one solve", (
    Field("status", 1, "-", "SLOSH_CTRL_* status", "int"),
    Field("path", 1, "-", "SLOSH_CTRL_PATH_*", "int"),
    Field("iterations", 1, "-", "interior-point iterations (0 on the separable path)", "int"),
    Field("spill", 1, "rad^2", "spill constraint value at the command (<= 0: holds)"),
    Field("residual", 1, "-", "KKT residual of the solution (scaled)"),
))

IN = Layout("in", "", "the inputs of one step, flushed, in one array (slosh_ctrl.c's data())", (
    Field("q", NQ, "rad", "joint positions"),
    Field("qd", NQ, "rad/s", "joint speeds"),
    Field("dp", NP, "rad, rad/s", "pendulum deviation dtheta, dtheta_dot, dphi, dphi_dot"),
    Field("xref", NA, "m, rad", "reference of x, y, z, oz0 at the next sample"),
    Field("xdref", NA, "m/s, rad/s", "reference speed at the next sample"),
))

BENCH_IN = Layout("bench_in", "", "one instance of the C-loop benchmark slosh_ctrl_bench", (
    Field("qp", QP.size, "-", "the problem data (layout QP)"),
    Field("qd", NQ, "rad/s", "joint speeds (braking command)"),
    Field("qdd_max", NQ, "rad/s^2", "joint acceleration limits (braking command)"),
))

BENCH_OUT = Layout("bench_out", "", "one result of the C-loop benchmark slosh_ctrl_bench", (
    Field("a", NA, "m/s^2, rad/s^2", "task acceleration"),
    Field("u", NQ, "rad/s^2", "joint acceleration command"),
    Field("status", 1, "-", "status"),
    Field("path", 1, "-", "solution path"),
    Field("iterations", 1, "-", "interior-point iterations"),
    Field("ns", 1, "ns", "median solve time"),
))

LAYOUTS = (CFG, QP, INFO, IN, BENCH_IN, BENCH_OUT)
