"""One test per assumption failure (docs/method.md §1): each is refused with an AssumptionError that
names it, at MultiPlant construction."""

from __future__ import annotations

import re

import numpy as np
import pytest

import oism

# A stable companion-form plant: den(s) = s^3 + 3 s^2 + 2 s + 1.
A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -3.0]])
B = np.array([[0.0], [0.0], [1.0]])


def test_a1_uncontrollable_plant() -> None:
    good = oism.Plant(A, B, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.2]])
    bad = oism.Plant(np.diag([-1.0, -2.0]), [[1.0], [0.0]], np.eye(2))
    with pytest.raises(oism.AssumptionError) as info:
        oism.MultiPlant([good, bad], 1.0)
    assert info.value.assumption == "A1"
    assert "plant 1" in str(info.value) and "not controllable" in str(info.value)


def test_a1_unobservable_plant() -> None:
    # y = x1 + x2 has numerator (1 + s); choosing den(-1) = 0 makes (A, C) unobservable.
    A_cancel = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -2.0]])
    bad = oism.Plant(A_cancel, B, [[1.0, 1.0, 0.0]])
    with pytest.raises(oism.AssumptionError) as info:
        oism.MultiPlant([bad], 1.0)
    assert info.value.assumption == "A1"
    assert "not observable" in str(info.value)


def test_a4_rank_cb_below_m() -> None:
    # C B = 0: the outputs do not see the input directly.
    p = oism.Plant(A, B, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    with pytest.raises(oism.AssumptionError) as info:
        oism.MultiPlant([p], 1.0)
    assert info.value.assumption == "A4"
    assert "rank(CB) = 0 < m = 1" in str(info.value)


def test_a4_with_two_inputs() -> None:
    B2 = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    # C B = [[1, 0], [1, 0]]: rank 1 < m = 2.
    p = oism.Plant(A, B2, [[0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    with pytest.raises(oism.AssumptionError) as info:
        oism.MultiPlant([p], np.eye(2))
    assert info.value.assumption == "A4"


def _listed_zeros(msg: str) -> np.ndarray:
    """The zeros in an A5 message: '... invariant zeros: [z1, z2, ...]' (a+bi for complex)."""
    m = re.search(r"invariant zeros: \[([^\]]*)\]", msg)
    assert m, msg
    return np.array([complex(z.strip().replace("i", "j")) for z in m.group(1).split(",")])


def test_a5_invariant_zeros_are_listed() -> None:
    # y1 = x1 + x2 -> (1 + s)/den, y2 = x2 + x3 -> s (1 + s)/den: a common zero at s = -1;
    # CB = [0, 1] has rank 1 = m and (A, C) is observable (den(-1) = 1), so A1 and A4 hold.
    # (Here C Ã^2 is rounding noise, which a zero finder must not amplify.)
    p = oism.Plant(A, B, [[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]])
    with pytest.raises(oism.AssumptionError) as info:
        oism.MultiPlant([p], 1.0)
    assert info.value.assumption == "A5"
    assert "invariant zeros" in str(info.value)
    np.testing.assert_allclose(_listed_zeros(str(info.value)), [-1.0], atol=1e-6)


def test_a5_zero_shared_by_plants_of_different_sizes() -> None:
    # The stack has a zero s only where every plant's G_a(s) u = 0 for one u: plant 1 as above
    # (p = 2) and plant 2 with y = x1 + x2 (p = 1) share s = -1.
    p1 = oism.Plant(A, B, [[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]])
    p2 = oism.Plant(A, B, [[1.0, 1.0, 0.0]])
    with pytest.raises(oism.AssumptionError) as info:
        oism.MultiPlant([p1, p2], 1.0)
    assert info.value.assumption == "A5"
    np.testing.assert_allclose(_listed_zeros(str(info.value)), [-1.0], atol=1e-6)


def test_a5_holds_when_one_plant_has_no_zero() -> None:
    p1 = oism.Plant(A, B, [[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]])
    p2 = oism.Plant(A, B, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.2]])
    system = oism.MultiPlant([p1, p2], 1.0)
    assert system.invariant_zeros().size == 0


def test_a5_square_system_cannot_satisfy_a4_and_a5() -> None:
    # p̄ = m = 1 with CB = 1 (A4 holds): A5 must fail, and the message says why.
    p = oism.Plant(A, B, [[0.0, 0.0, 1.0]])
    with pytest.raises(oism.AssumptionError) as info:
        oism.MultiPlant([p], 1.0)
    assert info.value.assumption == "A5"
    assert "A4 and A5 cannot both hold" in str(info.value)


def test_the_paper_system_satisfies_all() -> None:
    ex = oism.examples.paper()
    assert ex.system.invariant_zeros().size == 0
    assert ex.system.observability_index == 1
