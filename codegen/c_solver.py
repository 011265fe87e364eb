"""The generated C controller as the controller's solver, passed explicitly.

The Python controller (:class:`slosh_toolkit.control.controller.ReactiveController`) takes its solver
from the caller: ``solver_factory(robot, qcqp_cfg, params) -> solver``. :func:`c_solver` is that
factory for the generated C step (``solver = "c"``); the command line passes it::

    from slosh_toolkit.codegen.c_solver import c_controller_factory
    simulate(cfg, controller_factory=c_controller_factory())

Nothing is registered on import. A library that is missing or does not load, and a
configuration the generated ``slosh_ctrl_init`` rejects after the Python checks accepted it,
are internal failures (:class:`slosh_toolkit.errors.RuntimeFailure`, exit 1), not bad input.
"""

from __future__ import annotations

import functools

from slosh_toolkit.errors import InputError, RuntimeFailure

__all__ = ["c_solver", "c_filter", "c_controller_factory", "ControllerFactory", "solver_factory"]


def c_solver(robot, qcqp_cfg, params):
    """The generated C controller (:class:`slosh_toolkit.codegen.ctrl_binding.CController`) for
    a configuration and liquid parameters, on the cached ``libslosh_ctrl.so``.

    Parameters
    ----------
    robot : slosh_toolkit.robots.irb140.IRB140
        The robot the library is generated for.
    qcqp_cfg : slosh_toolkit.control.qcqp.QCQPConfig
        Task limits, weights, alpha_lim and the QCQP period.
    params : slosh_toolkit.liquid.pendulum.SloshParams
        The liquid model of the spill constraint.

    Returns
    -------
    CController

    Raises
    ------
    RuntimeFailure
        The library could not be built or loaded, or ``slosh_ctrl_init`` rejected the
        (already validated) configuration.
    """
    from slosh_toolkit.codegen.ctrl_generator import cached_controller
    from slosh_toolkit.codegen.ctrl_binding import CController

    shared = cached_controller(robot)
    try:
        return CController(shared, qcqp_cfg.vector(), params.vector())
    except OSError as e:
        raise RuntimeFailure(f"the generated C controller library {shared.name} does not load: {e}") from e
    except InputError as e:
        raise RuntimeFailure(f"the generated C controller rejected a validated configuration: {e}") from e


def solver_factory(name: str):
    """The ``solver_factory`` for the solver ``name``: :func:`c_solver` for ``"c"``, ``None``
    (the controller's own Python solvers) for ``"casadi"`` and ``"piqp"``."""
    return c_solver if name == "c" else None


def c_filter(robot, est):
    """The generated C filter (:class:`slosh_toolkit.codegen.est_binding.CEstimator`) set up like the
    Python one ``est``, from ``robot``'s C-loop library (the very code the C engine runs): the
    ``c_filter`` of :class:`slosh_toolkit.control.feedback.LiquidFeedback`."""
    from slosh_toolkit.codegen.est_binding import CEstimator
    from slosh_toolkit.codegen.loop_binding import cached_loop

    shared = cached_loop(robot)
    try:
        return CEstimator(shared, est)
    except OSError as e:
        raise RuntimeFailure(f"the generated C filter's library {shared.name} does not load: {e}") from e


class ControllerFactory:
    """The ``controller_factory`` of :func:`c_controller_factory`: called as
    ``(robot, params, ControllerConfig, x_target) -> controller``; its ``c_filter`` (None or
    :func:`c_filter`) is the camera feedback's filter the simulator takes with it."""

    def __init__(self, factory) -> None:
        from slosh_toolkit.codegen.c_engine import shaped_mode_oracle
        from slosh_toolkit.codegen.mpc_binding import c_axis_solvers
        from slosh_toolkit.control.controller import make_controller

        self._make = functools.partial(make_controller, solver_factory=factory,
                                       mpc_solvers=c_axis_solvers if factory is c_solver else None,
                                       mode_oracle=shaped_mode_oracle)
        self.c_filter = c_filter if factory is c_solver else None

    def __call__(self, robot, params, cfg, x_target):
        return self._make(robot, params, cfg, x_target)


def c_controller_factory(factory=c_solver) -> ControllerFactory:
    """A ``controller_factory`` for :func:`slosh_toolkit.control.simulator.simulate`: the controller its
    configuration names, with the generated C solver ``factory`` (for ``solver = "c"``; None: the
    Python solver the configuration names), for the MPC the C MPC's axis solvers
    (:func:`slosh_toolkit.codegen.mpc_binding.c_axis_solvers`: the MPC the HIL target and the C engine
    run), for the shaped controller its mode oracle
    (:func:`slosh_toolkit.codegen.c_engine.shaped_mode_oracle`: the reactive reference where the model
    finds it as fast and within the limit), and with the C solver the camera feedback's C filter
    (:func:`c_filter`: the run the C engine equals)."""
    return ControllerFactory(factory)
