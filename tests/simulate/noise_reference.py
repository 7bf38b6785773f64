"""The simulator's pose noise checked against its distribution, for tests/simulate/'s layout
tests: an SE(3) error as Pinocchio's log6 and its halves against their sigmas."""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def log6(T: np.ndarray) -> np.ndarray:
    """Pinocchio's ``log6`` of a (4, 4) transform: ``(rho, phi)``, m and rad."""
    return np.asarray(pin.log6(pin.SE3(T[:3, :3], T[:3, 3])).vector)


def within_sigma(xi: np.ndarray, sigma: tuple[float, float]) -> None:
    """xi (N, 6) ~ N(0, diag(sigma_p^2 I3, sigma_r^2 I3)): each half's mean within 4 of its
    sigmas, its standard deviation within 4 of its sigmas 1/sqrt(2 n) of 1 (k-sigma bounds)."""
    for part, s in ((xi[:, :3], sigma[0]), (xi[:, 3:], sigma[1])):
        z = part / s
        assert abs(z.mean()) < 4 / np.sqrt(z.size), z.mean()
        assert abs(z.std() - 1.0) < 4 / np.sqrt(2 * z.size), z.std()
