"""The small exact assignment against SciPy's linear_sum_assignment."""

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from skeletrack.assignment import MAX_ENUMERATED, min_cost_assignment


def scipy_reference(cost):
    allowed = np.isfinite(cost)
    r, c = linear_sum_assignment(np.where(allowed, cost, 1e6))
    ok = allowed[r, c]
    return r[ok], c[ok]


@pytest.mark.parametrize("shape", [(1, 1), (2, 2), (2, 5), (5, 2), (3, 7), (4, 4), (6, 6), (3, 30), (9, 9), (12, 20)])
def test_same_assignment_as_scipy_with_forbidden_pairs(shape):
    rng = np.random.default_rng(sum(shape))
    for _ in range(40):
        cost = rng.uniform(0, 1, shape)
        cost[rng.uniform(size=shape) < 0.4] = np.inf
        r, c = min_cost_assignment(cost)
        rr, cc = scipy_reference(cost)
        np.testing.assert_array_equal(r, rr)
        np.testing.assert_array_equal(c, cc)
        assert np.all(np.isfinite(cost[r, c])) and len(set(c.tolist())) == len(c)


def test_more_allowed_pairs_beat_a_lower_cost():
    cost = np.array([[0.1, 0.2], [0.15, np.inf]])  # row 0 alone would take column 0
    r, c = min_cost_assignment(cost)
    assert r.tolist() == [0, 1] and c.tolist() == [1, 0]


def test_nothing_allowed_and_bad_shapes():
    r, c = min_cost_assignment(np.full((3, 2), np.inf))
    assert r.size == 0 and c.size == 0
    r, c = min_cost_assignment(np.zeros((0, 4)))
    assert r.size == 0
    with pytest.raises(ValueError, match="2D"):
        min_cost_assignment(np.zeros(3))


def test_large_problems_go_to_scipy():
    rng = np.random.default_rng(1)
    cost = rng.uniform(0, 1, (8, 9))  # 9!/1! > MAX_ENUMERATED
    assert np.prod(range(2, 10)) > MAX_ENUMERATED
    r, c = min_cost_assignment(cost)
    rr, cc = scipy_reference(cost)
    np.testing.assert_array_equal(c, cc)
