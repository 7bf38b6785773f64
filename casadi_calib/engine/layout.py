"""Where each parameter block sits in the NLP: its free components in x, its nominal value in
the parameter vector, its tangent perturbation (all components) in the tangent vector; the
values of all blocks from (x, nominal)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from casadi_calib.engine.parameters import Block
from casadi_calib.errors import InputError


@dataclass
class Layout:
    """Where each block's free components and nominal value sit in the NLP's x and p."""

    blocks: tuple[Block, ...]
    x_slices: dict[str, slice] = field(default_factory=dict)
    p_slices: dict[str, slice] = field(default_factory=dict)
    t_slices: dict[str, slice] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = [b.name for b in self.blocks]
        if len(set(names)) != len(names):
            raise InputError(f"parameter block names must be distinct, got {names}")
        nx = npar = nt = 0
        for block in self.blocks:
            self.x_slices[block.name] = slice(nx, nx + len(block.free))
            self.p_slices[block.name] = slice(npar, npar + block.nominal_size)
            self.t_slices[block.name] = slice(nt, nt + block.tangent_dim)
            nx += len(block.free)
            npar += block.nominal_size
            nt += block.tangent_dim
        self.nx, self.np, self.nt = nx, npar, nt

    def block(self, name: str) -> Block:
        for b in self.blocks:
            if b.name == name:
                return b
        raise InputError(
            f"unknown parameter block {name!r}; blocks are {[b.name for b in self.blocks]}"
        )

    def component_labels(self) -> list[str]:
        """``block.component`` for every free component, in x order."""
        return [f"{b.name}.{b.names[i]}" for b in self.blocks for i in b.free]

    def full_xi(self, block: Block, x: Any) -> Any:
        """All ``dim`` perturbation components of a block from x (fixed ones are 0)."""
        free = x[self.x_slices[block.name]]
        parts = []
        k = 0
        for i in range(block.dim):
            if i in block.free:
                parts.append(free[k])
                k += 1
            else:
                parts.append(ca.DM(0.0) if isinstance(x, ca.DM) else type(x)(0.0))
        return ca.vertcat(*parts)

    def values(self, x: Any, p_nominal: Any) -> dict[str, Any]:
        """Block values as CasADi expressions of x and the flat nominal parameters."""
        return {
            b.name: b.value(b.unflatten(p_nominal[self.p_slices[b.name]]), self.full_xi(b, x))
            for b in self.blocks
        }

    def split_values(self, flat: np.ndarray) -> dict[str, np.ndarray]:
        """Inverse of :meth:`nominal_vector`: each block's numeric value from the flat vector."""
        return {
            b.name: flat[self.p_slices[b.name]].reshape(np.asarray(b.nominal).shape, order="F")
            for b in self.blocks
        }

    def flat_values(self, values: Mapping[str, Any]) -> Any:
        """Block values (CasADi) flattened column-major, in the layout of the nominal vector."""
        return ca.vertcat(*[ca.reshape(values[b.name], -1, 1) for b in self.blocks])

    def stepped(self, p_values: Any, delta: Any) -> dict[str, Any]:
        """Block values ``p_values`` (flat) each moved by its slice of the tangent ``delta``."""
        return {
            b.name: b.step(
                b.unflatten(p_values[self.p_slices[b.name]]), delta[self.t_slices[b.name]]
            )
            for b in self.blocks
        }

    def nominal_vector(self, nominals: Mapping[str, Any] | None = None) -> np.ndarray:
        nominals = nominals or {}
        return (
            np.concatenate([b.flatten(nominals.get(b.name, b.nominal)) for b in self.blocks])
            if self.blocks
            else np.zeros(0)
        )
