"""Planning a recording: which arm configurations to visit, and how many
(``casadi-calib plan``); the ``[plan]`` keys are in :mod:`casadi_calib.plan.keys`."""
