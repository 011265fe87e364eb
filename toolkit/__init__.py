"""slosh-toolkit: carry open liquid containers fast without spilling.

Subpackages and modules (one pipeline stage each):

- :mod:`slosh_toolkit.robot`       ABB IRB 140 kinematics (Table 5.1) as CasADi Functions
- :mod:`slosh_toolkit.slosh`       spherical-pendulum sloshing model, parameters, tank theory
- :mod:`slosh_toolkit.predict`     the slosh a given container path will cause
- :mod:`slosh_toolkit.scenarios`   the thesis's containers and motions (Tables 5.2-5.4)
- :mod:`slosh_toolkit.logs`        file formats (HDF5/CSV) and atomic output
- :mod:`slosh_toolkit.cli`         the ``slosh`` command

The method is the thesis "Robotic handling of liquids with spilling avoidance: a
constraint-based control approach" (R. Maderna, Politecnico di Milano, 2017), with the
corrections listed in the project's errata.
"""

from slosh_toolkit.errors import InputError, ParameterError, SloshError

__version__ = "0.1.0"

__all__ = ["InputError", "ParameterError", "SloshError", "__version__"]
