"""Closed forms of MODEL.md sections 3 and 5 against independent computations."""
import math

import numpy as np
import pytest
from scipy import integrate

from uavjam_ros import models


def _quad(f, a, b):
    val, err = integrate.quad(f, a, b, limit=400, epsabs=1e-14, epsrel=1e-12)
    return val


@pytest.mark.parametrize("z", [1e-6, 0.3, 5.0, 49.9, 50.0, 80.0, 600.0, 1e5, 1e12])
def test_scaled_exp1_matches_integral(z):
    # exp(z) E1(z) = int_0^inf exp(-t) / (z + t) dt, an independent form.
    ref = _quad(lambda t: math.exp(-t) / (z + t), 0, math.inf)
    assert models.scaled_exp1(np.array([z]))[0] == pytest.approx(ref, rel=1e-9)


@pytest.mark.parametrize("h_b,p,y_e", [(3.77, 1.0, 100.0), (3.77, 3.98, 100.0), (0.05, 1.0, 2.0),
                                       (10.0, 0.01, 1.0), (3.77, 1e-7, 100.0), (1e-3, 2.0, 100.0),
                                       (50.0, 0.5, 0.1)])
def test_paper_rate_matches_numerical_integration(h_b, p, y_e):
    # E[(log2(1 + h_b P) - log2(1 + h_e P))^+], h_e ~ Exp(mean y_e), integrated directly.
    def f(h):
        return (math.log2(1 + h_b * p) - math.log2(1 + h * p)) * math.exp(-h / y_e) / y_e

    ref = _quad(f, 0, h_b)
    got = models.paper_rate_bits(np.array([h_b]), np.array([p]), y_e)[0]
    assert got == pytest.approx(ref, rel=1e-7, abs=1e-15)


def test_paper_rate_derivatives_match_finite_differences():
    y_e = 100.0
    for h_b, p in [(3.77, 1.0), (0.5, 2.0), (10.0, 0.05)]:
        eps = 1e-6 * h_b
        fd = (models.paper_rate_bits(h_b + eps, p, y_e)
              - models.paper_rate_bits(h_b - eps, p, y_e)) / (2 * eps)
        assert models.paper_rate_dhb(h_b, p, y_e) == pytest.approx(float(fd), rel=1e-5)
        assert models.paper_rate_dhb(h_b, p, y_e) >= 0
        e2 = 1e-6 * p
        fd = (models.paper_rate_bits(h_b, p + e2, y_e)
              - models.paper_rate_bits(h_b, p - e2, y_e)) / (2 * e2)
        assert float(models.paper_rate_dp(h_b, p, y_e)) == pytest.approx(float(fd), rel=1e-5)


def test_no_nan_or_inf_at_extremes():
    h = np.array([0.0, 1e-300, 1e-12, 1.0, 1e6, 1e12])
    p = np.array([0.0, 1e-300, 1e-15, 1e-6, 1.0, 3.98])
    hh, pp = np.meshgrid(h, p)
    for y_e in (1e-3, 1.0, 100.0, 1e6):
        for arr in (models.paper_rate_bits(hh, pp, y_e), models.paper_rate_dhb(hh, pp, y_e),
                    models.paper_rate_dp(hh, pp, y_e)):
            assert np.all(np.isfinite(arr))
            assert np.all(arr >= 0)
    sinr = models.bob_sinr(pp, 0.04, 1e4, 1e9 * 300 ** -3.4, 1e9)
    assert np.all(np.isfinite(models.ergodic_rate_bits(sinr)))
    assert np.all(np.isfinite(models.ergodic_rate_bits(np.array([0.0, 1e-300, 1e300]))))


@pytest.mark.parametrize("c", [0.01, 0.5, 2.12, 30.0, 1e4])
def test_bob_euler_bound_vs_exact_and_monte_carlo(c):
    exact_int = _quad(lambda x: math.log2(1 + c * x) * math.exp(-x), 0, math.inf)
    exact = models.ergodic_rate_bits(np.array([c]))[0]
    assert exact == pytest.approx(exact_int, rel=1e-8)
    bound = models.rate_bits(models.BOB_BOUND_FACTOR * c)
    assert bound <= exact + 1e-12          # a lower bound ...
    assert bound >= exact - 1.0            # ... within 1 bit (its known gap is < 0.833 bits)
    rng = np.random.default_rng(1)
    z = rng.exponential(size=400_000)
    s = np.log2(1 + c * z)
    mc, se = s.mean(), s.std() / math.sqrt(len(s))
    assert abs(mc - exact) < 5 * se
    # Eve's Jensen bound is an upper bound of the same ergodic rate.
    assert models.rate_bits(c) >= exact - 1e-12


def test_max_jam_ratio_is_the_maximum_over_uav_positions():
    b = np.array([300.0, 0.0])
    for w, h in [((50.0, 30.0), 100.0), ((300.0, 20.0), 100.0), ((-100.0, 200.0), 60.0)]:
        w = np.array(w)
        xs = np.linspace(-3000, 3000, 3001)
        gx, gy = np.meshgrid(xs, xs)
        q = np.stack([gx, gy], -1)
        r = (((q - b) ** 2).sum(-1) + h * h) / (((q - w) ** 2).sum(-1) + h * h)
        bound = models.max_jam_ratio(np.linalg.norm(w - b), h)
        assert r.max() <= bound * (1 + 1e-12)
        assert r.max() >= bound * (1 - 1e-3)


def test_units():
    assert models.dbm_to_w(30) == pytest.approx(1.0)
    assert models.dbm_to_w(10) == pytest.approx(0.01)
    assert models.dbm_to_w(36) == pytest.approx(3.981, rel=1e-3)
    assert models.db_to_linear(90) == pytest.approx(1e9)
