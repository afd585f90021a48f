"""Controllers (paper §IV): SE(3) geometric, PID and LQR behind one interface. Pure math, no I/O.

* :mod:`offboard.control.base`: the :class:`~offboard.control.base.Controller` protocol
  (``update(t_s, state, reference) -> AttitudeThrust``, ``reset()``) and
  :func:`~offboard.control.base.make_controller` (``se3``, ``pid``, ``lqr``, ``lqr_full``).
* :mod:`offboard.control.se3`: eq. (52-59); ``attitude_moments`` is the autopilot's inner loop.
* :mod:`offboard.control.pid`: eq. (38-46). :mod:`offboard.control.lqr`: eq. (47-51).
* :mod:`offboard.control.thrust`: newtons <-> normalized command, hover-thrust estimator.
* :mod:`offboard.control.saturation`: tilt and thrust limits with altitude priority.
* :mod:`offboard.control.gains`: ``configs/gains/<vehicle>.toml``, typed and validated.
"""

from offboard.control.base import CONTROLLER_NAMES, Controller, make_controller

__all__ = ["CONTROLLER_NAMES", "Controller", "make_controller"]
