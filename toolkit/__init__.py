"""slosh-toolkit: carry open liquid containers fast without spilling.

Modules, in pipeline order (one stage each):

- :mod:`slosh_toolkit.robot`              ABB IRB 140 kinematics (Table 5.1) as CasADi Functions
- :mod:`slosh_toolkit.slosh`              spherical-pendulum sloshing model, parameters, tank theory
- :mod:`slosh_toolkit.scenarios`          the thesis's containers and motions (Tables 5.2-5.4)
- :mod:`slosh_toolkit.paths`              simple container paths for demos and tests
- :mod:`slosh_toolkit.predict`            the slosh a given container path will cause
- :mod:`slosh_toolkit.constraint`         the spill-avoidance constraint's coefficients (Sec. 4.3)
- :mod:`slosh_toolkit.constraint_truth`   its numeric truth (integrated post-pulse responses)
- :mod:`slosh_toolkit.constraint_compare` the constraint against the truth (``slosh constraint compare``)
- :mod:`slosh_toolkit.otg`                on-line trajectory generation (Sec. 4.1.1)
- :mod:`slosh_toolkit.shaping`            the input-shaped reference of the ``shaped`` controller
- :mod:`slosh_toolkit.qcqp`               the QCQP of one control step, as one CasADi Function
- :mod:`slosh_toolkit.solvers`            its solvers and the commands used when it fails
- :mod:`slosh_toolkit.controller`         the reactive (and shaped) controller's step
- :mod:`slosh_toolkit.plant`              the simulated robot and liquid of the closed loop
- :mod:`slosh_toolkit.closed_loop`        the closed-loop cycle shared by simulation and HIL
- :mod:`slosh_toolkit.simulate`           the closed-loop simulation (``slosh simulate``)
- :mod:`slosh_toolkit.perception`         the sloshing angle from depth images (Ch. 3)
- :mod:`slosh_toolkit.layouts`            the data layouts shared by Python and C
- :mod:`slosh_toolkit.logs`               file formats (HDF5/CSV/JSON)
- :mod:`slosh_toolkit.outputs`            outputs checked before any work, written atomically
- :mod:`slosh_toolkit.limits`             the plausible range of every numeric input
- :mod:`slosh_toolkit.errors`             typed exceptions (bad input: exit 2; internal: exit 1)
- :mod:`slosh_toolkit.plotting`           figures
- :mod:`slosh_toolkit.cli`, :mod:`slosh_toolkit.commands`  the ``slosh`` command

Subpackages: :mod:`slosh_toolkit.identification` (the liquid's parameters from recordings) and
:mod:`slosh_toolkit.codegen` (the generated C controller, its benchmark and the HIL target).

The method is the thesis "Robotic handling of liquids with spilling avoidance: a
constraint-based control approach" (R. Maderna, Politecnico di Milano, 2017), with the
corrections listed in the project's errata.
"""

from slosh_toolkit.errors import InputError, ParameterError, SloshError

__version__ = "0.1.0"

__all__ = ["InputError", "ParameterError", "SloshError", "__version__"]
