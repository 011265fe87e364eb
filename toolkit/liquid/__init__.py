"""The liquid: the spherical-pendulum model of the first sloshing mode, its parameters from tank
theory, the liquid model options, predictions along a container path, and the spill constraint.

- :mod:`~slosh_toolkit.liquid.pendulum`: the nonlinear and linearised pendulum (thesis Sec. 4.2,
  eq. 4.6-4.12), :class:`~slosh_toolkit.liquid.pendulum.SloshParams` (wn [rad/s], xi), tank theory
  (eq. 5.1 with docs/errata.md 1-3) and the integrators;
- :mod:`~slosh_toolkit.liquid.models`: the options of ``slosh predict --model`` (modal wall height,
  rotation, amplitude-dependent damping), CasADi expressions like the pendulum's;
- :mod:`~slosh_toolkit.liquid.paths`: container paths (the check every path passes, straight lines
  under a trapezoidal profile, the orientation columns and the upright check);
- :mod:`~slosh_toolkit.liquid.tilt`: the liquid in a tilting container (the pendulum's pivot on the
  container's axis; the angle and the wall height from that axis);
- :mod:`~slosh_toolkit.liquid.prediction`: the sloshing a container path causes (``slosh predict``);
- :mod:`~slosh_toolkit.liquid.spill_constraint`: the spill constraint's coefficients t0..p2 derived
  symbolically (Sec. 4.3, docs/errata.md 7-8), :mod:`~slosh_toolkit.liquid.constraint_truth` its
  numeric truth and :mod:`~slosh_toolkit.liquid.constraint_check` the comparison of the two
  (``slosh constraint compare``);
- :mod:`~slosh_toolkit.liquid.params_file`: the params file (``load_params``, ``save_params``:
  docs/formats.md).

In: the liquid's parameters (a params file, a tank's geometry) and the container's motion (a path
or the robot's joints). Out: pendulum states and sloshing angles [rad], wall heights [m], the
constraint's coefficients. Imports only :mod:`slosh_toolkit.errors` and
:mod:`slosh_toolkit.files` besides itself.
"""
