"""power.roots_of: the end gradients computed once give the same x(lam) as
root_decreasing on its own, and x(lam) is the root found by an independent bisection."""
import numpy as np

from uavjam_ros.solver.power import budget_split, root_decreasing, roots_of


def _problem(seed: int):
    rng = np.random.default_rng(seed)
    n = 40
    a, b = rng.uniform(0.1, 2.0, (2, n))
    c = rng.uniform(0.0, 1.5, n)
    hi = rng.uniform(0.5, 3.0, n)
    calls = []

    def grad(x, idx):  # decreasing and convex in x: a/(1 + b x) - c
        calls.append(len(idx) == len(hi) and np.array_equal(x, hi))
        return a[idx] / (1.0 + b[idx] * x) - c[idx]

    def hess(x, idx):
        return -a[idx] * b[idx] / (1.0 + b[idx] * x) ** 2

    return a, b, c, hi, grad, hess, calls


def _bisect(a, b, c, hi, lam):
    """Per slot, grad = lam on [0, hi] by plain bisection (0 or hi where it has no root)."""
    lo_x, hi_x = np.zeros_like(hi), hi.copy()
    for _ in range(200):
        mid = 0.5 * (lo_x + hi_x)
        up = a / (1.0 + b * mid) - c > lam
        lo_x, hi_x = np.where(up, mid, lo_x), np.where(up, hi_x, mid)
    x = 0.5 * (lo_x + hi_x)
    x[a / (1.0 + b * hi) - c > lam] = hi[a / (1.0 + b * hi) - c > lam]
    x[a - c <= lam] = 0.0
    return x


def test_roots_of_matches_root_decreasing_and_bisection():
    for seed in range(3):
        a, b, c, hi, grad, hess, calls = _problem(seed)
        x_of, g0 = roots_of(grad, hess, hi)
        np.testing.assert_array_equal(g0, a - c)
        for lam in (0.0, 0.05, 0.3, 1.0):
            x, dx = x_of(lam)
            x_ref, dx_ref = root_decreasing(grad, hess, hi, lam)
            np.testing.assert_array_equal(x, x_ref)
            np.testing.assert_array_equal(dx, dx_ref)
            np.testing.assert_allclose(x, _bisect(a, b, c, hi, lam), rtol=0, atol=1e-9)
        for h in (hess, None):  # bisection only, as the paper steps use it
            x_of, _ = roots_of(grad, h, hi, iters=60)
            np.testing.assert_allclose(x_of(0.2)[0], _bisect(a, b, c, hi, 0.2), atol=1e-9)


def test_roots_of_evaluates_the_ends_once():
    a, b, c, hi, grad, hess, calls = _problem(7)
    x_of, _ = roots_of(grad, hess, hi)
    budget = 0.3 * hi.sum()
    x = budget_split(x_of, budget, float((a - c).max()))
    assert abs(x.sum() - budget) <= 1e-9 * budget
    # the gradient at hi over all slots: once, for every lam budget_split tried
    assert len(calls) > 3 and calls.count(True) == 1
