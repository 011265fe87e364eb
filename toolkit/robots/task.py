"""Task files: your robot, your container, your waypoints (TOML, read with :mod:`tomllib`).

.. code-block:: toml

    robot = "ur5"                  # built-in (slosh_toolkit.robots.registry), or a URDF path with base_link, tip_link
    tool_xyz = [0.0, 0.0, 0.10]    # container frame in the flange frame [m]
    tool_rpy_deg = [0.0, 0.0, 0.0] # its roll, pitch, yaw [deg]; its z axis is the container's axis
    alpha_lim_deg = 10             # sloshing limit [deg]; "inf" for none
    max_tilt_deg = 0               # optional: the container may lean this far on the way [deg] (slosh plan)
    controller = "shaped"          # optional: "shaped" (default) or "reactive"
    [container]                    # radius and fill [m] (tank theory), params = "file.json", or name = "mug"
    radius = 0.033
    fill = 0.05
    [limits]                       # optional
    acceleration = [5, 5, 5, 5, 5, 5]  # [rad/s^2] per joint (default: slosh_toolkit.robots.registry.ACCEL_DEFAULTS)
    velocity_scale = 1.0           # of the URDF's joint speed limits, in (0, 1]
    [[waypoints]]                  # the first is the start, at rest
    q_deg = [0, -90, 90, -90, -90, 0]
    [[waypoints]]
    position = [0.45, 0.20, 0.30]  # container-frame origin in the base frame [m], upright
    yaw_deg = 0                    # optional
    dwell = 0.3                    # optional: seconds at rest here [s]

Every field is checked when the file is read (:func:`load_task`); a bad one raises
:class:`slosh_toolkit.errors.InputError` naming the field (the command line exits 2). Position
waypoints are solved by inverse kinematics (:func:`solve_waypoints`): the container upright,
the configuration nearest to the previous waypoint's within the joint limits; an unreachable one
is refused naming the waypoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slosh_toolkit.errors import InputError, raise_if_interrupted
from slosh_toolkit.files.limits import LIMITS
from slosh_toolkit.files.logs import finite_number, short_repr

__all__ = ["Waypoint", "Task", "load_task", "task_inputs", "solve_waypoints", "TASK_KEYS", "SHIPPED", "shipped_task",
           "read_number", "read_vector"]

SHIPPED = Path(__file__).with_name("tasks")  # the shipped task files (the thesis motions among them)


def shipped_task(name: str) -> Path:
    """The shipped task file ``name`` (``thesis-sim``, ``thesis-exp``, ``ur5_pick_place``, ...)."""
    p = SHIPPED / f"{name}.toml"
    if not p.is_file():
        names = ", ".join(sorted(f.stem for f in SHIPPED.glob("*.toml")))
        raise InputError(f"no shipped task {name!r} (shipped: {names})")
    return p

TASK_KEYS = {"robot", "base_link", "tip_link", "tool_xyz", "tool_rpy_deg", "alpha_lim_deg", "max_tilt_deg", "controller", "container",
             "limits", "waypoints", "name", "t_max"}
_CONTROLLERS = ("shaped", "reactive", "mpc")
MAX_TASK_BYTES = 1 << 20  # a task file is a few hundred bytes
MAX_WAYPOINTS = int(LIMITS["waypoints"].hi)  # a pick-and-place cell has a few; the run's log keeps them all
MAX_VECTOR = 16  # entries of a vector field (joints of an arm, 3 for a position)
MAX_NAME = 200  # characters of a name field (name, base_link, tip_link)
MAX_PATH = 4096  # characters of a file path in a task file (robot, container params)
UPRIGHT_TOL_DEG = 1.0  # a waypoint's container axis within this of the vertical [deg]
SINGULAR_SV = 1e-3  # a waypoint whose task Jacobian has a smaller singular value is refused [m, rad]


@dataclass(frozen=True)
class Waypoint:
    """One waypoint: joint positions ``q`` [rad], or a container ``position`` [m] (with an
    optional ``yaw`` [rad]); ``dwell`` [s] at rest there."""

    q: tuple[float, ...] | None = None
    position: tuple[float, float, float] | None = None
    yaw: float | None = None
    dwell: float = 0.0


@dataclass(frozen=True)
class Task:
    """A task file's content, checked (SI units: m, rad, s).

    Attributes
    ----------
    name : str
    robot : str
        Built-in name or URDF path (relative paths resolved against the task file).
    base_link, tip_link : str or None
    tool_xyz : (3,) tuple [m]
    tool_rpy : (3,) tuple [rad]
    alpha_lim : float [rad] (inf: no limit)
    controller : str
    container : dict
        ``{"radius", "fill"}`` [m], ``{"params": path}`` or ``{"name": builtin}``.
    acceleration : tuple or None
        Joint acceleration limits [rad/s^2], one per joint (None: the robot's default).
    velocity_scale : float
    waypoints : tuple of Waypoint
    t_max : float
        Longest simulated time per leg [s].
    source : str
        The file.
    max_tilt : float
        How far the container may lean from upright along the way [rad] (0: upright; ``slosh plan``
        then bounds the liquid's angle to the container's axis).
    """

    name: str
    robot: str
    base_link: str | None
    tip_link: str | None
    tool_xyz: tuple[float, ...]
    tool_rpy: tuple[float, ...]
    alpha_lim: float
    controller: str
    container: dict
    acceleration: tuple[float, ...] | None
    velocity_scale: float
    waypoints: tuple[Waypoint, ...]
    t_max: float = 20.0
    source: str = ""
    max_tilt: float = 0.0
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def tool(self) -> np.ndarray:
        """Flange to container frame (4, 4)."""
        from slosh_toolkit.robots.urdf import tool_transform

        return tool_transform(self.tool_xyz, self.tool_rpy)

    def robot_model(self):
        """The robot (built once per task), with the task's tool and limits."""
        if "robot" not in self._cache:
            from slosh_toolkit.robots.registry import get_robot

            tool = None if np.allclose(self.tool(), np.eye(4)) else self.tool()
            r = get_robot(self.robot, tool=tool, base_link=self.base_link, tip_link=self.tip_link,
                          velocity_scale=self.velocity_scale)
            if self.acceleration is not None and len(self.acceleration) != r.limits.n:
                raise InputError(f"task {self.name}: limits.acceleration has {len(self.acceleration)} entries, "
                                 f"the robot {getattr(r, 'name', self.robot)} has {r.limits.n} joints")
            self._cache["robot"] = r
        return self._cache["robot"]

    def qdd_max(self) -> tuple[float, ...]:
        """Joint acceleration limits [rad/s^2]: the task's, or the robot's default."""
        from slosh_toolkit.robots.registry import BUILTIN

        if self.acceleration is not None:
            return self.acceleration
        spec = BUILTIN.get(str(self.robot).lower())
        if spec is None:
            raise InputError(f"task {self.name}: a URDF robot needs limits.acceleration (URDF has none)")
        return spec.accel

    def params(self):
        """The liquid (:class:`slosh_toolkit.liquid.pendulum.SloshParams`) of the container."""
        from slosh_toolkit.liquid.pendulum import MILK, tank_theory

        c = self.container
        if "params" in c:
            from slosh_toolkit.liquid.params_file import load_params

            return load_params(c["params"])[0]
        if "name" in c:
            from slosh_toolkit.robots.scenarios import get_container

            return get_container(c["name"]).params()
        return tank_theory(c["radius"], c["fill"], MILK, self.alpha_lim if math.isfinite(self.alpha_lim)
                           else math.radians(15.0)).params(source=f"task {self.name}: tank theory")

    def input_files(self) -> list[str]:
        """The files the task file names (its container's params file, its URDF): inputs of a run,
        as the task file itself is."""
        files = [self.container["params"]] if "params" in self.container else []
        if str(self.robot).lower().endswith(".urdf"):
            files.append(str(self.robot))
        return files

    def joint_waypoints(self) -> list[np.ndarray]:
        """Every waypoint as joint positions [rad] (:func:`solve_waypoints`), computed once."""
        if "q" not in self._cache:
            self._cache["q"] = solve_waypoints(self.robot_model(), self.waypoints, self.name)
        return self._cache["q"]


def read_number(d: dict, key: str, where: str, lo: float = -math.inf, hi: float = math.inf, allow_inf: bool = False,
         default=None) -> float:
    """The number ``d[key]`` within ``[lo, hi]`` (or ``inf``), ``default`` when absent (None: required);
    InputError naming ``where`` and the field."""
    if key not in d:
        if default is None:
            raise InputError(f"{where}: missing {key}")
        return default
    v = d[key]
    if allow_inf and isinstance(v, str) and v.strip().lower() == "inf":
        return math.inf
    x = finite_number(v)
    if x is None:
        alt = ' or "inf"' if allow_inf else ""
        raise InputError(f"{where}: {key} must be a finite number{alt}, got {short_repr(v)}")
    if not lo <= x <= hi:
        raise InputError(f"{where}: {key} must lie in [{lo:g}, {hi:g}], got {short_repr(v)}")
    return x


def read_vector(d: dict, key: str, where: str, n: int | None = None, default=None, positive: bool = False,
            bound: float = math.inf):
    """The list of numbers ``d[key]`` (``n`` entries, each within ``+-bound``) as a tuple, ``default``
    when absent (None: required); InputError naming ``where`` and the field."""
    if key not in d:
        if default is None:
            raise InputError(f"{where}: missing {key}")
        return default
    v = d[key]
    if not isinstance(v, list) or not v or any(isinstance(e, bool) or not isinstance(e, (int, float)) for e in v):
        raise InputError(f"{where}: {key} must be a list of numbers, got {short_repr(v)}")
    if len(v) > MAX_VECTOR:
        raise InputError(f"{where}: {key} has {len(v)} entries, at most {MAX_VECTOR}")
    if n is not None and len(v) != n:
        raise InputError(f"{where}: {key} must have {n} entries, got {len(v)}")
    x = [finite_number(e) for e in v]
    if any(e is None for e in x) or (positive and not all(e > 0 for e in x)):
        raise InputError(f"{where}: {key} must be finite{' and > 0' if positive else ''}, got {short_repr(v)}")
    if not all(abs(e) <= bound for e in x):
        raise InputError(f"{where}: {key} must lie within +-{bound:g}, got {short_repr(v)}")
    return tuple(x)


def _container(d, where: str, base: Path) -> dict:
    if not isinstance(d, dict):
        raise InputError(f"{where}: [container] is missing or not a table")
    if "params" in d:
        if not isinstance(d["params"], str) or not d["params"] or len(d["params"]) > MAX_PATH:
            raise InputError(f"{where} [container]: params must be a file path, got {short_repr(d['params'])}")
        p = Path(d["params"])
        return {"params": str(p if p.is_absolute() else base / p)}
    if "name" in d:
        from slosh_toolkit.robots.scenarios import get_container

        get_container(str(d["name"]))
        return {"name": str(d["name"])}
    return {"radius": read_number(d, "radius", f"{where} [container]", 1e-3, 2.0),
            "fill": read_number(d, "fill", f"{where} [container]", 1e-3, 2.0)}


def _waypoint(w, k: int, where: str) -> Waypoint:
    here = f"{where} waypoint {k + 1}"
    if not isinstance(w, dict):
        raise InputError(f"{here}: not a table")
    unknown = set(w) - {"q_deg", "position", "yaw_deg", "dwell"}
    if unknown:
        raise InputError(f"{here}: unknown field {short_repr(sorted(unknown)[0])}")
    dwell = read_number(w, "dwell", here, 0.0, 60.0, default=0.0)
    if ("q_deg" in w) == ("position" in w):
        raise InputError(f"{here}: give either q_deg or position")
    if "q_deg" in w:
        return Waypoint(q=tuple(math.radians(e) for e in read_vector(w, "q_deg", here, bound=3600.0)), dwell=dwell)
    pos = read_vector(w, "position", here, 3, bound=10.0)
    yaw = math.radians(read_number(w, "yaw_deg", here, -360.0, 360.0)) if "yaw_deg" in w else None
    return Waypoint(position=pos, yaw=yaw, dwell=dwell)


def load_task(path: str | Path) -> Task:
    """Read and check the task file ``path`` (module docstring); InputError naming the bad field."""
    from slosh_toolkit.files.logs import read_toml

    p = Path(path)
    where = f"task file {str(p)!r}"
    d = read_toml(p, "task file", MAX_TASK_BYTES)
    unknown = set(d) - TASK_KEYS
    if unknown:
        raise InputError(f"{where}: unknown field {short_repr(sorted(unknown)[0])}")
    if not isinstance(d.get("robot"), str) or not d["robot"]:
        raise InputError(f"{where}: robot must be a built-in name or a URDF path, got {short_repr(d.get('robot'))}")
    robot = d["robot"]
    if robot.lower().endswith(".urdf") and not Path(robot).is_absolute():
        robot = str(p.parent / robot)
    controller = d.get("controller", "shaped")
    if controller not in _CONTROLLERS:
        raise InputError(f"{where}: controller must be one of {', '.join(_CONTROLLERS)}, got {short_repr(controller)}")
    lim = d.get("limits", {})
    if not isinstance(lim, dict):
        raise InputError(f"{where}: [limits] must be a table")
    wps = d.get("waypoints")
    if not isinstance(wps, list) or len(wps) < 2:
        raise InputError(f"{where}: waypoints must list at least two [[waypoints]] (the start and a goal), "
                         f"got {0 if not isinstance(wps, list) else len(wps)}")
    if len(wps) > MAX_WAYPOINTS:
        raise InputError(f"{where}: {len(wps)} waypoints, at most {MAX_WAYPOINTS} (split the task into several)")
    for key, most in (("name", MAX_NAME), ("base_link", MAX_NAME), ("tip_link", MAX_NAME), ("robot", MAX_PATH)):
        if key in d and (not isinstance(d[key], str) or len(d[key]) > most):
            raise InputError(f"{where}: {key} must be text of at most {most} characters, got {short_repr(d[key])}")
    waypoints = tuple(_waypoint(w, k, where) for k, w in enumerate(wps))
    if waypoints[0].q is None:
        raise InputError(f"{where} waypoint 1: the start must be given as q_deg (joint positions)")
    alpha = read_number(d, "alpha_lim_deg", where, 0.1, 90.0, allow_inf=True)
    return Task(name=str(d.get("name", p.stem)), robot=robot, base_link=d.get("base_link"), tip_link=d.get("tip_link"),
                tool_xyz=read_vector(d, "tool_xyz", where, 3, default=(0.0, 0.0, 0.0), bound=2.0),
                tool_rpy=tuple(math.radians(e) for e in read_vector(d, "tool_rpy_deg", where, 3, default=(0.0, 0.0, 0.0),
                                                            bound=360.0)),
                alpha_lim=math.radians(alpha) if math.isfinite(alpha) else math.inf, controller=controller,
                container=_container(d.get("container"), where, p.parent),
                acceleration=read_vector(lim, "acceleration", f"{where} [limits]", default=None, positive=True,
                                     bound=1000.0)
                if "acceleration" in lim else None,
                velocity_scale=read_number(lim, "velocity_scale", f"{where} [limits]", 1e-3, 1.0, default=1.0),
                waypoints=waypoints, t_max=read_number(d, "t_max", where, 1.0, 600.0, default=20.0), source=str(p),
                max_tilt=math.radians(read_number(d, "max_tilt_deg", where, 0.0, 45.0, default=0.0)))


def task_inputs(path: str | Path) -> list[str]:
    """The files the task file ``path`` names (:meth:`Task.input_files`); InputError if it is bad."""
    return load_task(path).input_files()


def solve_waypoints(robot, waypoints, label: str = "task") -> list[np.ndarray]:
    """Joint positions [rad] of every waypoint: joint waypoints as given (checked against the
    limits), position waypoints by inverse kinematics from the previous one (:func:`_ik`)."""
    out: list[np.ndarray] = []
    lim = robot.limits
    for k, w in enumerate(waypoints):
        here = f"{label} waypoint {k + 1}"
        if w.q is not None:
            q = np.asarray(w.q, float)
            if q.size != lim.n:
                raise InputError(f"{here}: q_deg has {q.size} entries, the robot has {lim.n} joints")
        else:
            q = _ik(robot, np.asarray(w.position, float), w.yaw, out[-1], here)
        sv = np.linalg.svd(robot.jac_np(q), compute_uv=False)
        if not np.all(np.isfinite(sv)) or sv[-1] < SINGULAR_SV:
            raise InputError(f"{here}: the configuration is singular (the task Jacobian's smallest singular value is "
                             f"{sv[-1]:.2g}): move the waypoint away from it")
        tilt = _tilt_deg(robot, q)
        if tilt > UPRIGHT_TOL_DEG:
            raise InputError(f"{here}: the container is not upright there (its axis is {tilt:.1f} deg from the "
                             "vertical; check tool_rpy_deg and the joint positions)")
        if not lim.contains(q):
            bad = int(np.argmax((q < np.asarray(lim.q_min)) | (q > np.asarray(lim.q_max))))
            raise InputError(f"{here}: joint {bad + 1} at {math.degrees(q[bad]):.1f} deg is outside its range "
                             f"[{math.degrees(lim.q_min[bad]):.1f}, {math.degrees(lim.q_max[bad]):.1f}] deg")
        out.append(q)
    return out


def _tilt_deg(robot, q) -> float:
    """Angle [deg] between the container's axis (the task frame's x axis) and the vertical."""
    x = robot.fk_np(q)
    axis_z = math.sin(x[4]) * -math.cos(x[5])  # R_task[2, 0] = -cos(oz1) sin(oy)
    return math.degrees(math.acos(max(-1.0, min(1.0, axis_z))))


def _ik(robot, position: np.ndarray, yaw: float | None, q_prev: np.ndarray, here: str) -> np.ndarray:
    """The configuration nearest to ``q_prev`` with the container frame's origin at ``position``
    and its axis vertical, pointing up (``oy = pi/2``, ``oz1 = pi``), and with ``oz0 = yaw + pi/2``
    when ``yaw`` is given (the container frame's x axis at ``yaw`` on a URDF robot), within the
    joint limits (ipopt, from ``q_prev`` and then from seeded random starts)."""
    import casadi as ca

    n = robot.limits.n
    q = ca.SX.sym("q", n)
    x = robot.fk(q)
    g = [x[0:3] - position, ca.cos(x[4]), ca.sin(x[5])]  # position, oy = pi/2, oz1 = 0 or pi ...
    up = [-ca.cos(x[5])]  # ... pi: the axis up
    if yaw is not None:
        g.append(ca.sin(x[3] - yaw - math.pi / 2))
        up.append(ca.cos(x[3] - yaw - math.pi / 2))
    gv = ca.vertcat(*g)
    nlp = {"x": q, "f": ca.sumsqr(q - q_prev), "g": ca.vertcat(gv, *up)}
    solver = ca.nlpsol("ik", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-12,
                                            "ipopt.sb": "yes"})
    n_up = 1 if yaw is None else 2
    lbg = np.r_[np.zeros(gv.shape[0]), np.zeros(n_up)]
    ubg = np.r_[np.zeros(gv.shape[0]), 2.0 * np.ones(n_up)]
    lo, hi = np.asarray(robot.limits.q_min), np.asarray(robot.limits.q_max)
    rng = np.random.default_rng(0)
    starts = [q_prev] + [rng.uniform(np.maximum(lo, -math.pi), np.minimum(hi, math.pi)) for _ in range(8)]
    best = None
    for q0 in starts:
        r = solver(x0=np.clip(q0, lo, hi), lbx=lo, ubx=hi, lbg=lbg, ubg=ubg)
        raise_if_interrupted()
        qs = np.asarray(r["x"]).ravel()
        res = np.asarray(ca.Function("g", [q], [gv])(qs)).ravel()
        if np.all(np.isfinite(qs)) and np.max(np.abs(res)) <= 1e-9:
            if best is None or np.sum((qs - q_prev) ** 2) < np.sum((best - q_prev) ** 2):
                best = qs
            if q0 is q_prev:
                break
    if best is None:
        raise InputError(f"{here}: position {position.tolist()} m is unreachable with the container upright "
                         "within the joint limits")
    return best
