"""Where each block sits in the NLP (engine/layout.py): slices counted by hand for a vector
block with a fixed component, an SO(3) block about two axes (3 tangent components) and an
SE(3) block; values of x and the nominal vector against scipy's rotation and the matrix
exponential of the twist; the messages in full. No solve."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from casadi_calib.engine.layout import Layout
from casadi_calib.engine.parameters import SE3Block, SO3Block, VectorBlock
from casadi_calib.errors import InputError
from tests.engine.pose_fit import twist

C_NOMINAL = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
T_NOMINAL = np.eye(4)
T_NOMINAL[:3, :3] = Rotation.from_rotvec([0.0, 0.4, 0.0]).as_matrix()
T_NOMINAL[:3, 3] = [1.0, 2.0, 3.0]


def layout() -> Layout:
    """v: 3 components, "b" fixed; C: about rx and rz (2 free, 3 tangent); T: 6, "z" fixed."""
    return Layout((
        VectorBlock("v", [1.0, 2.0, 3.0], names=("a", "b", "c"), fixed=("b",)),
        SO3Block("C", C_NOMINAL, axes=("rz", "rx")),
        SE3Block("T", T_NOMINAL, fixed=("z",)),
    ))


def test_slices_and_sizes_counted_by_hand() -> None:
    lay = layout()
    # x: v's a, c (2); C's rx, rz (2); T's x, y, rx, ry, rz (5)
    assert lay.x_slices == {"v": slice(0, 2), "C": slice(2, 4), "T": slice(4, 9)}
    # p: 3 + 9 + 16 numbers
    assert lay.p_slices == {"v": slice(0, 3), "C": slice(3, 12), "T": slice(12, 28)}
    # tangent: 3 + 3 (SO(3) whatever its axes) + 6
    assert lay.t_slices == {"v": slice(0, 3), "C": slice(3, 6), "T": slice(6, 12)}
    assert (lay.nx, lay.np, lay.nt) == (9, 28, 12)
    assert lay.component_labels() == [
        "v.a", "v.c", "C.rx", "C.rz", "T.x", "T.y", "T.rx", "T.ry", "T.rz"]


def test_no_blocks_have_no_sizes_and_an_empty_nominal() -> None:
    lay = Layout(())
    assert (lay.nx, lay.np, lay.nt) == (0, 0, 0)
    assert lay.nominal_vector().shape == (0,)
    assert lay.component_labels() == []


def test_block_names_must_be_distinct_and_known() -> None:
    with pytest.raises(InputError) as err:
        Layout((VectorBlock("v", [1.0]), VectorBlock("w", [1.0]), VectorBlock("v", [2.0])))
    assert str(err.value) == "parameter block names must be distinct, got ['v', 'w', 'v']"
    lay = layout()
    assert lay.block("C") is lay.blocks[1]
    with pytest.raises(InputError) as err:
        lay.block("D")
    assert str(err.value) == "unknown parameter block 'D'; blocks are ['v', 'C', 'T']"


def test_full_xi_puts_zeros_at_the_fixed_components() -> None:
    lay = layout()
    x = np.arange(1.0, 10.0)
    v, _, T = lay.blocks
    got = [np.asarray(lay.full_xi(b, ca.DM(x))).ravel() for b in lay.blocks]
    assert [g.tolist() for g in got] == [[1.0, 0.0, 2.0], [3.0, 4.0], [5.0, 6.0, 0.0, 7.0, 8.0,
                                                                        9.0]]
    assert all(isinstance(lay.full_xi(b, ca.DM(x)), ca.DM) for b in lay.blocks)
    xs = ca.SX.sym("x", 9)
    symbolic = lay.full_xi(T, xs)
    assert isinstance(symbolic, ca.SX)
    f = ca.Function("f", [xs], [symbolic])
    assert np.asarray(f(x)).ravel().tolist() == [5.0, 6.0, 0.0, 7.0, 8.0, 9.0]
    mx = ca.MX.sym("x", 9)
    assert isinstance(lay.full_xi(v, mx), ca.MX)


def test_values_of_x_and_the_nominal_vector() -> None:
    """v = v0 + [a, 0, c]; C = C0 exp([rx, 0, rz]^); T = T0 expm(twist([x, y, 0, rx, ry, rz]))."""
    lay = layout()
    p = lay.nominal_vector()
    assert p.tolist() == [1.0, 2.0, 3.0, *C_NOMINAL.ravel(order="F"), *T_NOMINAL.ravel(order="F")]
    x = np.array([0.5, -0.25, 0.1, 0.2, 0.01, -0.02, 0.03, -0.04, 0.05])
    xs, ps = ca.SX.sym("x", lay.nx), ca.SX.sym("p", lay.np)
    values = lay.values(xs, ps)
    assert list(values) == ["v", "C", "T"]
    f = ca.Function("f", [xs, ps], [values["v"], values["C"], values["T"]])
    v, C, T = (np.asarray(o) for o in f(x, p))
    np.testing.assert_allclose(v.ravel(), [1.5, 2.0, 2.75], rtol=1e-15)
    np.testing.assert_allclose(C, C_NOMINAL @ Rotation.from_rotvec([0.1, 0.0, 0.2]).as_matrix(),
                               atol=1e-14)
    xi = np.array([0.01, -0.02, 0.0, 0.03, -0.04, 0.05])
    np.testing.assert_allclose(T, T_NOMINAL @ expm(twist(xi)), atol=1e-14)
    # flat_values is the nominal vector's layout, and split_values its inverse
    flat = ca.Function("g", [xs, ps], [lay.flat_values(values)])(x, p)
    split = lay.split_values(np.asarray(flat).ravel())
    np.testing.assert_allclose(split["v"], v.ravel(), rtol=1e-15)
    np.testing.assert_allclose(split["C"], C, rtol=1e-15)
    np.testing.assert_allclose(split["T"], T, rtol=1e-15)
    assert split["v"].shape == (3,) and split["C"].shape == (3, 3)


def test_the_nominal_vector_of_other_values() -> None:
    lay = layout()
    T = np.eye(4)
    T[:3, 3] = [4.0, 5.0, 6.0]
    p = lay.nominal_vector({"T": T, "v": np.array([7.0, 8.0, 9.0])})
    assert p[:3].tolist() == [7.0, 8.0, 9.0]
    np.testing.assert_allclose(p[3:12], C_NOMINAL.ravel(order="F"))
    assert p[12:].tolist() == T.ravel(order="F").tolist()
    assert p[24:27].tolist() == [4.0, 5.0, 6.0]  # column-major: the last column's numbers
    assert lay.split_values(p)["T"].tolist() == T.tolist()


def test_stepped_moves_each_block_by_its_whole_tangent_slice() -> None:
    """Every tangent component, the fixed ones too: v + d[0:3], C exp(d[3:6]^), T expm(d[6:])."""
    lay = layout()
    p = lay.nominal_vector()
    d = np.array([0.1, 0.2, 0.3, 0.04, -0.05, 0.06, 0.7, -0.8, 0.9, 0.01, 0.02, -0.03])
    ps, ds = ca.SX.sym("p", lay.np), ca.SX.sym("d", lay.nt)
    stepped = lay.stepped(ps, ds)
    assert list(stepped) == ["v", "C", "T"]
    v, C, T = (np.asarray(o) for o in ca.Function(
        "f", [ps, ds], [stepped["v"], stepped["C"], stepped["T"]])(p, d))
    np.testing.assert_allclose(v.ravel(), [1.1, 2.2, 3.3], rtol=1e-15)
    np.testing.assert_allclose(C, C_NOMINAL @ Rotation.from_rotvec(d[3:6]).as_matrix(),
                               atol=1e-14)
    np.testing.assert_allclose(T, T_NOMINAL @ expm(twist(d[6:])), atol=1e-14)
