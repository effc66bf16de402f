"""The Python surface: Plant, MultiPlant, array-likes, python-control, the example."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import block_diag

import oism

A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -2.0]])
B = np.array([[0.0], [0.0], [1.0]])
C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.2]])


def test_public_names() -> None:
    for name in oism.__all__:
        assert hasattr(oism, name), name
    assert isinstance(oism.__version__, str)


def test_plant_defaults_and_attributes() -> None:
    p = oism.Plant(A, B, C)
    assert (p.n, p.m, p.p) == (3, 1, 2)
    np.testing.assert_array_equal(p.A, A)
    np.testing.assert_array_equal(p.B, B)
    np.testing.assert_array_equal(p.C, C)
    np.testing.assert_array_equal(p.Q, np.eye(3))
    np.testing.assert_array_equal(p.G, np.eye(3))
    assert p.d is None
    np.testing.assert_array_equal(p.d_at(1.0), np.zeros(3))
    assert repr(p) == "Plant(n=3, m=1, p=2, d=zero)"
    # Returned arrays are copies.
    p.A[0, 0] = 99.0
    assert p.A[0, 0] == 0.0


def test_plant_d_kinds() -> None:
    d = np.array([0.0, 0.0, 0.2])
    p = oism.Plant(A, B, C, d=d)
    assert p.d is d
    np.testing.assert_array_equal(p.d_at(3.0), d)

    def f(t: float) -> list[float]:
        return [t, 0.0, 1.0]

    p = oism.Plant(A, B, C, d=f)
    assert p.d is f
    np.testing.assert_array_equal(p.d_at(2.0), [2.0, 0.0, 1.0])
    assert "callable" in repr(p)


def test_array_likes_any_stride_and_dtype() -> None:
    ref = oism.Plant(A, B, C)
    big = np.zeros((6, 6))
    big[::2, ::2] = A
    strided = big[::2, ::2]
    assert not strided.flags.c_contiguous
    variants = [
        dict(A=A.tolist(), B=B.tolist(), C=C.tolist()),
        dict(A=np.asfortranarray(A), B=B, C=np.asfortranarray(C)),
        dict(A=strided, B=B, C=C),
        dict(A=A.T.copy().T, B=B.astype(np.float32), C=C.astype(">f8")),
        dict(A=A, B=np.array([[0], [0], [1]], dtype=np.int64), C=C),
    ]
    for kw in variants:
        p = oism.Plant(**kw)
        np.testing.assert_array_equal(p.A, ref.A)
        np.testing.assert_array_equal(p.B, ref.B)
        np.testing.assert_allclose(p.C, ref.C, rtol=1e-7)
    # A scalar is read as 1x1 (handy for R).
    sys_ = oism.MultiPlant([ref], 2)
    np.testing.assert_array_equal(sys_.R, [[2.0]])


def test_multiplant_stacks_and_checks() -> None:
    p1 = oism.Plant(A, B, C, d=[0.0, 0.0, 0.2])
    A2 = np.array([[0.0, 1.0], [-2.0, -1.0]])
    p2 = oism.Plant(A2, [[0.0], [1.0]], [[1.0, 0.5]])
    s = oism.MultiPlant([p1, p2], 1.0)
    assert (s.N, s.n, s.m, s.p, len(s)) == (2, 5, 1, 3, 2)
    assert s.x_offsets == [0, 3, 5] and s.y_offsets == [0, 2, 3]
    np.testing.assert_array_equal(s.A, block_diag(A, A2))
    np.testing.assert_array_equal(s.B, np.vstack([B, [[0.0], [1.0]]]))
    np.testing.assert_array_equal(s.C, block_diag(C, [[1.0, 0.5]]))
    # G = (CB)^+ with G C B = I, Ã = (I - B G C) A.
    np.testing.assert_allclose(s.G @ s.C @ s.B, np.eye(1), atol=1e-14)
    np.testing.assert_allclose(s.G, np.linalg.pinv(s.C @ s.B), atol=1e-14)
    np.testing.assert_allclose(s.A_tilde, (np.eye(5) - s.B @ s.G @ s.C) @ s.A, atol=1e-14)
    index = s.observability_index
    H = np.vstack([s.C @ np.linalg.matrix_power(s.A_tilde, k) for k in range(index + 1)])
    np.testing.assert_allclose(s.H, H, atol=1e-12)
    assert np.linalg.matrix_rank(H) == 5
    np.testing.assert_allclose(s.H_pinv, np.linalg.pinv(H), atol=1e-10)
    z = s.invariant_zeros()
    assert z.dtype == np.complex128 and z.size == 0
    np.testing.assert_array_equal(s.d(0.0), [0.0, 0.0, 0.2, 0.0, 0.0])
    assert s.plants[0] is p1 and s.plants[1] is p2
    assert "N=2" in repr(s)
    # Any iterable of plants; R defaults to the identity.
    s2 = oism.MultiPlant(iter([p1, p2]))
    np.testing.assert_array_equal(s2.R, np.eye(1))


class _DuckStateSpace:
    def __init__(self, A, B, C, D=None, dt=0):
        self.A, self.B, self.C, self.D, self.dt = A, B, C, D, dt


def test_from_statespace_duck_typed() -> None:
    p = oism.Plant.from_statespace(_DuckStateSpace(A, B, C, D=np.zeros((2, 1))), d=[0.0, 0.0, 1.0])
    np.testing.assert_array_equal(p.A, A)
    np.testing.assert_array_equal(p.d_at(0.0), [0.0, 0.0, 1.0])
    with pytest.raises(oism.InvalidValueError) as e:
        oism.Plant.from_statespace(_DuckStateSpace(A, B, C, D=np.ones((2, 1))))
    assert e.value.name == "sys.D"
    with pytest.raises(oism.InvalidValueError) as e:
        oism.Plant.from_statespace(_DuckStateSpace(A, B, C, dt=0.1))
    assert e.value.name == "sys.dt"
    with pytest.raises(TypeError, match="no attribute `A`"):
        oism.Plant.from_statespace(object())


def test_from_statespace_python_control() -> None:
    control = pytest.importorskip("control")
    ss = control.ss(A, B, C, np.zeros((2, 1)))
    p = oism.Plant.from_statespace(ss)
    np.testing.assert_array_equal(p.A, A)
    np.testing.assert_array_equal(p.B, B)
    np.testing.assert_array_equal(p.C, C)


def test_paper_example() -> None:
    ex = oism.examples.paper()
    assert ex.T == 5.0
    assert ex.x0.shape == (9,)
    np.testing.assert_array_equal(ex.x0, [1, 0, 0, 0.5, 0.5, 0, -1, 0.5, 0])
    np.testing.assert_array_equal(ex.d, np.tile([0.0, 0.0, 0.2], 3))
    s = ex.system
    assert (s.N, s.n, s.m, s.p, s.observability_index) == (3, 9, 1, 6, 1)
    assert np.linalg.matrix_rank(s.C @ s.B) == 1
    assert np.linalg.svd(s.H, compute_uv=False).min() == pytest.approx(0.141, abs=1e-3)
    g = ex.gamma
    if callable(g):
        assert g(0.5) == pytest.approx(np.sin(0.5))
    assert "sin" in ex.description
