"""``casadi-calib verify``: is an earlier calibration still good for a new recording?

:mod:`~casadi_calib.problem_file.verify_keys` declares ``[verify]`` (read for every kind by the
parser, so this package's ``__init__`` imports nothing heavy),
:mod:`~casadi_calib.verify.compare` compares each persisting component of the old and the new
estimate, :mod:`~casadi_calib.verify.run` re-solves the new recording, evaluates it under the
old calibration (where the kind can, :meth:`~casadi_calib.kinds.kind.Kind.evaluate`) and
decides, :mod:`~casadi_calib.verify.write` writes ``verify.json``, ``verify.html`` and the
table."""
