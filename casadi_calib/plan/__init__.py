"""Planning a recording: which arm configurations to visit, and how many
(``casadi-calib plan``); the arm kind declares the ``[plan]`` keys
(:mod:`casadi_calib.kinds.arm_plan`)."""
