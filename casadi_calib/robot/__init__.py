"""The robot: its Pinocchio model read from a URDF (:mod:`.model`) and its forward kinematics
as CasADi expressions (:mod:`.kinematics`)."""
