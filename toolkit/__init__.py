"""slosh-toolkit: carry open liquid containers fast without spilling.

Subpackages and modules (one pipeline stage each):

- :mod:`toolkit.robot`       ABB IRB 140 kinematics (Table 5.1) as CasADi Functions
- :mod:`toolkit.slosh`       spherical-pendulum sloshing model, parameters, tank theory
- :mod:`toolkit.predict`     the slosh a given container path will cause
- :mod:`toolkit.scenarios`   the thesis's containers and motions (Tables 5.2-5.4)
- :mod:`toolkit.logs`        file formats (HDF5/CSV) and atomic output
- :mod:`toolkit.cli`         the ``slosh`` command

The method is the thesis "Robotic handling of liquids with spilling avoidance: a
constraint-based control approach" (R. Maderna, Politecnico di Milano, 2017), with the
corrections listed in the project's errata.
"""

from toolkit.errors import InputError, ParameterError, SloshError

__version__ = "0.1.0"

__all__ = ["InputError", "ParameterError", "SloshError", "__version__"]
