"""Argument types and options shared by the ``slosh`` sub-commands."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass, field

from slosh_toolkit.errors import InputError
from slosh_toolkit.files.limits import arg_angle_deg, arg_float, arg_int


__all__ = [
    "CommandResult",
    "IOSpec",
    "declare_io",
    "ExtraNeed",
    "declare_extra",
    "arg_float",
    "arg_int",
    "arg_angle_deg",
    "add_json_flag",
    "add_params_options",
    "params_from_args",
    "add_run_options",
    "run_config",
    "add_controller_option",
    "add_events_option",
    "check_events",
    "events_text",
]


@dataclass
class CommandResult:
    """What a command returns: the JSON object for ``--json`` and the text for humans."""

    data: dict = field(default_factory=dict)
    text: str = ""


class NamedInput(str):
    """An input path named inside another input file (``named_in``), for the messages."""

    def __new__(cls, path: str, named_in: str) -> "NamedInput":
        obj = super().__new__(cls, path)
        obj.named_in = named_in
        return obj

    def shown(self) -> str:
        return f"{str(self)!r} (named in {self.named_in!r})"


def _task_files(path: str) -> list[str]:
    from slosh_toolkit.robots.task import task_inputs

    return task_inputs(path)


def _spec_files(path: str) -> list[str]:
    from slosh_toolkit.sweeps.spec import spec_inputs

    return spec_inputs(path)


#: What a command writes into a folder output, by option (glob; ``"*"``: anything, at any depth):
#: the figures of ``--plot`` are PNG files at the folder's top.
FOLDER_WRITES = {"plot": "*.png"}

#: Input options whose file names further inputs: option name -> the files it names.
NAMED_FILES = {"task": _task_files, "spec": _spec_files}


@dataclass(frozen=True)
class IOSpec:
    """Which options of a command name files it reads and files or folders it writes.

    The CLI checks the outputs against the inputs before any work
    (:func:`slosh_toolkit.files.outputs.check_outputs`) and runs the command in a
    :func:`slosh_toolkit.files.outputs.transaction` that protects the inputs and removes the outputs of a
    failing run.

    Attributes
    ----------
    inputs : tuple of str
        Argument names (``args.<name>``) holding an input path or a list of them.
    files, dirs : tuple of str
        Argument names holding an output file, or an output folder.
    """

    inputs: tuple[str, ...] = ()
    files: tuple[str, ...] = ()
    dirs: tuple[str, ...] = ()

    def input_paths(self, args: argparse.Namespace) -> list[str]:
        """Every file the run reads: the options' and the files those name (a task file's params
        file and URDF, a sweep spec's task file and paths: :data:`NAMED_FILES`). A bad task file or
        spec raises its InputError here, before any work."""
        out: list[str] = []
        for name in self.inputs:
            v = getattr(args, name, None)
            if v is None:
                continue
            given = [str(x) for x in (v if isinstance(v, (list, tuple)) else [v])]
            out.extend(given)
            if name in NAMED_FILES:
                for path in given:
                    out.extend(NamedInput(f, path) for f in NAMED_FILES[name](path))
        return out

    def outputs(self, args: argparse.Namespace) -> list:
        from slosh_toolkit.files.outputs import Output

        res = []
        for kind, names in (("file", self.files), ("dir", self.dirs)):
            for name in names:
                v = getattr(args, name, None)
                if v is not None:
                    res.append(Output(str(v), "--" + name.replace("_", "-"), kind, FOLDER_WRITES.get(name, "*")))
        return res


def declare_io(p: argparse.ArgumentParser, inputs: tuple[str, ...] = (), files: tuple[str, ...] = (),
               dirs: tuple[str, ...] = ()) -> None:
    """Declare the command's input and output options (see :class:`IOSpec`)."""
    p.set_defaults(_io=IOSpec(tuple(inputs), tuple(files), tuple(dirs)))


@dataclass(frozen=True)
class ExtraNeed:
    """The optional extra (:mod:`slosh_toolkit.extras`) a command needs, always or for some runs.

    The CLI calls :meth:`check` first, before the inputs are read and the outputs checked: a
    missing extra exits 2 with one line that names it, and nothing is written.

    Attributes
    ----------
    extra : str
        ``"sweep"``, ``"egm"`` or ``"bench"``.
    what : str
        What needs it, for the message (``"slosh sweep"``).
    when : callable or None
        ``when(args)``: whether this run needs it (None: every run).
    hint : str
        Appended to the message (another way to run without the extra).
    """

    extra: str
    what: str
    when: Callable[[argparse.Namespace], bool] | None = None
    hint: str = ""

    def check(self, args: argparse.Namespace) -> None:
        """Raise :class:`slosh_toolkit.extras.MissingExtra` when this run needs the extra and it is missing."""
        from slosh_toolkit.extras import MissingExtra, require

        if self.when is not None and not self.when(args):
            return
        try:
            require(self.extra, self.what)
        except MissingExtra as e:
            if not self.hint:
                raise
            raise MissingExtra(f"{e}; {self.hint}") from None


def declare_extra(p: argparse.ArgumentParser, extra: str, what: str,
                  when: Callable[[argparse.Namespace], bool] | None = None, hint: str = "") -> None:
    """Declare the extra the command needs (see :class:`ExtraNeed`)."""
    p.set_defaults(_extra=ExtraNeed(extra, what, when, hint))


def add_json_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object (SI units, radians) on stdout")


def add_params_options(p: argparse.ArgumentParser, required: bool = True) -> None:
    """``--wn W --xi X | --params FILE``."""
    g = p.add_argument_group("sloshing model (give --wn and --xi, or --params)")
    g.add_argument("--wn", type=arg_float("wn"), metavar="W", help="natural frequency [rad/s], in (0, 1000]")
    g.add_argument("--xi", type=arg_float("xi"), metavar="X", help="damping ratio [-], 0 <= xi < 1")
    g.add_argument("--params", metavar="FILE",
                   help="params file (JSON written by 'slosh identify --out' or 'slosh params --out')")
    p.set_defaults(_params_required=required)


def params_from_args(args: argparse.Namespace, default=None):
    """The :class:`SloshParams` (and the geometry dict) chosen by the options.

    Raises
    ------
    InputError
        When both or neither of ``--params`` and ``--wn/--xi`` are given.
    """
    from slosh_toolkit.liquid.params_file import load_params
    from slosh_toolkit.liquid.pendulum import SloshParams

    have_pair = args.wn is not None or args.xi is not None
    if args.params and have_pair:
        raise InputError("give either --params or --wn/--xi, not both")
    if args.params:
        return load_params(args.params)
    if have_pair:
        if args.wn is None or args.xi is None:
            raise InputError("--wn and --xi go together")
        return SloshParams(args.wn, args.xi, source="command line"), {}
    if default is not None:
        return default, {}
    raise InputError("no sloshing model: give --wn W --xi X or --params FILE")


def add_run_options(p: argparse.ArgumentParser, tasks: bool = False) -> None:
    """The closed-loop run's scenario options: ``--scenario --alpha-lim [--params] [--container]``;
    with ``tasks``, ``--scenario NAME | --task FILE`` and ``--alpha-lim`` optional for a task
    (:func:`run_target`)."""
    if tasks:
        g = p.add_mutually_exclusive_group(required=True)
        g.add_argument("--scenario", help="thesis-sim (Table 5.3) or thesis-exp (Table 5.4)")
        g.add_argument("--task", metavar="FILE.toml",
                       help="a task file: robot (irb140, ur5, ur10, panda or a URDF), tool, container, limit "
                            "and waypoints (docs/tasks.md)")
        p.add_argument("--alpha-lim", type=arg_angle_deg(), metavar="DEG",
                       help="sloshing limit [deg] in (0, 90), or inf for none (required with --scenario; a task "
                            "file's alpha_lim_deg by default)")
    else:
        p.add_argument("--scenario", required=True, help="thesis-sim (Table 5.3) or thesis-exp (Table 5.4)")
        p.add_argument("--alpha-lim", required=True, type=arg_angle_deg(), metavar="DEG",
                       help="sloshing limit [deg] in (0, 90), or inf for none")
    p.add_argument("--params", metavar="FILE", help="liquid params file (default: the scenario container's "
                                                    "identified values of Sec. 5.2.1)")
    p.add_argument("--container", help="mug or glass (default: the scenario's)")


def run_config(cls, args, common: dict):
    """The run configuration (``SimConfig`` or ``HILConfig``) of the options of
    :func:`add_run_options` with ``tasks``: ``cls.for_task`` for ``--task`` (the options given
    replace the file's), else the scenario's with the defaults (shaped controller, 20 s)."""
    from slosh_toolkit.errors import InputError

    if args.scenario is not None and args.alpha_lim is None:
        raise InputError("--alpha-lim is required with --scenario")
    if args.task is not None and args.container:
        raise InputError("--container goes with --scenario; a task file names its container")
    given = {k: v for k, v in (("alpha_lim", args.alpha_lim), ("controller", args.controller),
                               ("t_max", args.t_max)) if v is not None}
    if args.task is not None:
        return cls.for_task(args.task, **common, **given)
    return cls(scenario=args.scenario, container=args.container,
               **{"controller": "shaped", "t_max": 20.0, **common, **given})


def add_controller_option(p: argparse.ArgumentParser, what: str = "the controller", tasks: bool = False,
                          mpc: bool = False) -> None:
    """``--controller reactive|shaped[|mpc]`` (with ``tasks``: a task file's ``controller`` by default;
    ``mpc``: offer the MPC, which the Python closed loop and the HIL target run, not slosh-egm)."""
    p.add_argument("--controller", choices=("reactive", "shaped", "mpc") if mpc else ("reactive", "shaped"),
                   default=None if tasks else "shaped",
                   help=f"{what}: reactive, the thesis's (trajectory generation from the actual state each cycle); "
                        "shaped, a ZV-shaped reference when the limit is tight (stops at 7 and 5 deg with calm "
                        "liquid; docs/controller.md), else the reactive one"
                        + ("; mpc, the receding-horizon reference re-solved each cycle (docs/mpc.md: faster "
                           "than both at 10 and 15 deg; in the HIL target as C on DAQP)" if mpc else "")
                        + (" (default: shaped with --scenario, the task file's with --task)" if tasks else ""))


def add_camera_options(g, preroll: bool = True) -> None:
    """The simulated camera and its filter (``--camera-*``, :class:`slosh_toolkit.control.feedback.CameraConfig`)
    on the parser or group ``g``, with its defaults; ``preroll``: offer ``--camera-preroll`` (the simulator's)."""
    from slosh_toolkit.control.feedback import CameraConfig

    d = CameraConfig()
    g.add_argument("--camera-rate", type=arg_float("camera_rate"), default=d.rate, metavar="HZ", help="frame rate [Hz]")
    g.add_argument("--camera-latency", type=arg_float("camera_latency"), default=d.latency, metavar="S",
                   help="delay from a frame to its angles [s], at most 0.2")
    g.add_argument("--camera-noise-deg", type=arg_float("camera_noise_deg"), default=d.noise_deg, metavar="DEG",
                   help="noise of each measured angle [deg] (standard deviation)")
    g.add_argument("--camera-drop", type=arg_float("camera_drop"), default=d.drop, metavar="P",
                   help="probability that a frame is lost, in [0, 0.9]")
    g.add_argument("--camera-seed", type=arg_int("seed"), default=d.seed, metavar="N", help="seed of the camera's noise")
    g.add_argument("--camera-fixed-wn", action="store_true",
                   help="the filter keeps the model's natural frequency (by default it estimates it too, starting "
                        "at the model's)")
    g.add_argument("--camera-kappa", type=arg_float("camera_kappa"), default=d.kappa, metavar="K",
                   help="the spill limit is lowered by K standard deviations of the estimated sloshing amplitude "
                        "(0: trust the estimate as exact)")
    if preroll:
        g.add_argument("--camera-preroll", type=arg_float("camera_preroll"), default=d.preroll, metavar="S",
                       help="the camera watches the liquid for S [s] before the motion, the robot at rest (0: the "
                            "filter starts with the motion, and the robot waits until its estimate has settled)")


def camera_from_args(args: argparse.Namespace):
    """The :class:`slosh_toolkit.control.feedback.CameraConfig` of :func:`add_camera_options`' options."""
    from slosh_toolkit.control.feedback import CameraConfig

    kw = {"preroll": args.camera_preroll} if hasattr(args, "camera_preroll") else {}
    return CameraConfig(rate=args.camera_rate, latency=args.camera_latency, noise_deg=args.camera_noise_deg,
                        drop=args.camera_drop, seed=args.camera_seed, adapt_wn=not args.camera_fixed_wn,
                        kappa=args.camera_kappa, **kw)


def add_events_option(p: argparse.ArgumentParser) -> None:
    """``--events FILE.toml``: on-line events (:mod:`slosh_toolkit.control.events`)."""
    p.add_argument("--events", metavar="FILE.toml",
                   help="on-line events the controller learns only when they happen: new targets "
                        "(target = [x, y, z] or q_deg = [...]) and emergency stops (stop = true), each at a "
                        "time after the start (docs/events.md)")


def check_events(args) -> None:
    """Read and check ``--events`` before any work (InputError naming the file and the field)."""
    if getattr(args, "events", None):
        from slosh_toolkit.control.events import load_events

        load_events(args.events)


def events_text(data: dict) -> str:
    """One line per delivered event of a run's summary (``data["events"]``), each starting with a newline."""
    import math

    text = ""
    for e in data.get("events", []):
        after = e["reached_after"]
        text += (f"\n  {e['kind']} at {e['at']:.3f} s: " + (f"at rest {after:.3f} s later" if math.isfinite(after)
                                                            else "not settled") +
                 (f", {1e3 * e['distance']:.1f} mm of braking" if "distance" in e else ""))
    return text


def add_plan_option(p: argparse.ArgumentParser, stop: str) -> None:
    """``--plan PLAN.h5``: the target plays a plan (:mod:`slosh_toolkit.planning.playback`); ``stop``
    names what takes its stored stops."""
    p.add_argument("--plan", metavar="PLAN.h5",
                   help="play a plan's trajectory log (slosh plan, upright or --max-tilt; with --stops its stored "
                        "stops) on the target instead of controlling: each cycle the plan's joint acceleration, "
                        f"with a joint PD on the tracking error; {stop} takes the next stored stop (docs/hil.md, "
                        "'Playing a plan'). Give the plan's --scenario or --task; --alpha-lim defaults to the plan's")
    from slosh_toolkit.planning.tracking import TRACK_MODES

    p.add_argument("--track", choices=TRACK_MODES, default=TRACK_MODES[0],
                   help="with --plan: what the player's feedback brings back to the plan: the joints (a joint PD) "
                        "or the liquid too (time-varying LQR gains along the plan, computed before the run: a "
                        "liquid off the plan, from lost commands or a liquid unlike the model, is steered back). "
                        "The liquid needs room beside the plan's accelerations: plan with slosh plan "
                        "--accel-share 0.85 (docs/hil.md, 'Closing the loop on the liquid')")


def plan_args(args) -> None:
    """``--plan``: the play controller, the plan's limit unless ``--alpha-lim``; its scenario or task
    must be the one given."""
    from pathlib import Path

    from slosh_toolkit.planning.playback import read_play_plan

    if args.controller not in (None, "play"):
        raise InputError(f"--plan plays the plan: no --controller (got {args.controller!r})")
    play = read_play_plan(args.plan)
    src = play.source or {}
    if args.scenario is not None and src.get("scenario") not in (None, args.scenario):
        raise InputError(f"the plan {args.plan!r} is of the scenario {src['scenario']!r}, not {args.scenario!r}")
    if args.task is not None and src.get("task") and Path(src["task"]).name != Path(args.task).name:
        raise InputError(f"the plan {args.plan!r} is of the task {src['task']!r}, not {args.task!r}")
    args.controller = "play"
    if args.alpha_lim is None:
        args.alpha_lim = play.alpha_lim
