"""Every channel, rate and secrecy formula of MODEL.md, in one place.

Sections 3 (the `consistent` model, the default) and 5 (the seed paper's model). All
functions are vectorized with numpy broadcasting; rates are in bits/s/Hz unless a name says
`_nats`. Nothing here produces NaN or inf for valid (finite, non-negative) inputs.
"""
from __future__ import annotations

import functools
import math

from dataclasses import dataclass

import numpy as np

from .geometry import ground_dist_m, uav_sq_dist_m2  # noqa: F401  (uav_sq_dist_m2 re-exported)

EULER_GAMMA = 0.5772156649015329
#: exp(-euler_gamma): Bob's ergodic-rate lower bound E[ln(1+c z)] >= ln(1 + c exp(-gamma)).
BOB_BOUND_FACTOR = math.exp(-EULER_GAMMA)
LN2 = math.log(2.0)


# ---- units ---------------------------------------------------------------------------------
def db_to_linear(db: float) -> float:
    return 10.0 ** (db / 10.0)


def dbm_to_w(dbm: float) -> float:
    """MODEL.md section 2: W = 10**(dBm/10) / 1000."""
    return 10.0 ** (dbm / 10.0) / 1000.0


def w_to_dbm(w: float) -> float:
    return 10.0 * math.log10(w * 1000.0)


# ---- geometry (the distances live in geometry.py; re-exported for the formulas here) ---------
def ground_gain(d_m: np.ndarray, gamma0: float, psi: float) -> np.ndarray:
    """Alice-to-ground mean SNR per watt, gamma0 * d**(-psi) (Rayleigh mean)."""
    return gamma0 * np.power(np.asarray(d_m, float), -psi)


@dataclass(frozen=True)
class Channel:
    """The channel constants of a scenario, computed once: gamma0 = beta0 (linear), the path
    loss exponent psi, the altitude H, the ground nodes, c_ab = gamma0 d_ab**(-psi) (Alice to
    Bob, also the paper's h_b numerator) and Eve's mean gain y_e of the paper's model."""

    gamma0: float
    psi: float
    altitude_m: float
    alice_xy_m: tuple[float, float]
    bob_xy_m: tuple[float, float]
    c_ab: float
    eve_mean_gain: float

    @classmethod
    def of(cls, sc) -> "Channel":
        alice, bob = tuple(map(float, sc.alice_m[:2])), tuple(map(float, sc.bob_m[:2]))
        g0, psi = sc.gamma0, sc.path_loss_exponent
        return cls(g0, psi, float(sc.altitude_m), alice, bob,
                   float(ground_gain(ground_dist_m(bob, alice), g0, psi)), sc.eve_mean_gain)

    def c_aw(self, points_xy_m: np.ndarray) -> np.ndarray:
        """gamma0 d_aw**(-psi) for ground points w (Alice to each point)."""
        return ground_gain(ground_dist_m(points_xy_m, self.alice_xy_m), self.gamma0, self.psi)

    def d_b_m2(self, q_xy: np.ndarray) -> np.ndarray:
        """D_b[n], the UAV-Bob squared distance."""
        return uav_sq_dist_m2(q_xy, self.bob_xy_m, self.altitude_m)


# ---- consistent model (MODEL.md section 3) ---------------------------------------------------
def bob_sinr(p_a_w, p_u_w, d_b_m2, c_ab, gamma0):
    """SINR_b: Euler lower bound of Bob's ergodic rate; c_ab = gamma0 * d_ab**(-psi)."""
    return BOB_BOUND_FACTOR * p_a_w * c_ab / (p_u_w * gamma0 / d_b_m2 + 1.0)


def bob_gain_per_w(p_u_w, d_b_m2, c_ab, gamma0):
    """SINR_b per watt of P_a: e^-gamma c_ab / (P_u gamma0 / D_b + 1) (Bob's channel term)."""
    return BOB_BOUND_FACTOR * c_ab / (p_u_w * gamma0 / d_b_m2 + 1.0)


def eve_jam_den(p_u_w, d_w_m2, gamma0):
    """P_u gamma0 / D_w + 1: Eve's jamming plus noise over the noise, the denominator of her
    SINR and of its gain per watt (the solver keeps it while only P_a changes)."""
    return p_u_w * gamma0 / d_w_m2 + 1.0


def eve_gain_per_w(p_u_w, d_w_m2, c_aw, gamma0, den=None):
    """SINR_e(w) per watt of P_a: c_aw / (P_u gamma0 / D_w + 1); `den`: eve_jam_den's value
    if known (the same bits)."""
    return c_aw / (eve_jam_den(p_u_w, d_w_m2, gamma0) if den is None else den)


def eve_sinr(p_a_w, p_u_w, d_w_m2, c_aw, gamma0, den=None):
    """SINR_e(w): Jensen upper bound of Eve's ergodic rate; c_aw = gamma0 * d_aw**(-psi);
    `den`: eve_jam_den's value if known (the same bits)."""
    return p_a_w * c_aw / (eve_jam_den(p_u_w, d_w_m2, gamma0) if den is None else den)


# ---- a fleet (MODEL.md section 8): the jamming adds up at every receiver -------------------
def fleet_jamming(p_u_w, d_m2, gamma0):
    """J_X[n] = sum_k P_u,k[n] gamma0 / D_k,X[n] (leading axis k). Every SINR above takes
    it as P_u = J, D = 1, gamma0 = 1 (P_u gamma0 / D is the jamming at the receiver)."""
    return np.sum(np.asarray(p_u_w, float) * gamma0 / np.asarray(d_m2, float), axis=0)


def rate_bits(sinr) -> np.ndarray:
    """log2(1 + SINR), bits/s/Hz."""
    return np.log1p(sinr) / LN2


def rate_nats(sinr) -> np.ndarray:
    """ln(1 + SINR); the optimizer works in nats and reports bits."""
    return np.log1p(sinr)


def secrecy_bits(r_b, r_e) -> np.ndarray:
    """Per-slot secrecy, max(0, R_b - R_e)."""
    return np.maximum(0.0, r_b - r_e)


#: exp(z) E1(z) is tabulated on t = ln z in [_EXP1_T_LO, ln _EXP1_CF_Z) with this step
#: (cubic Hermite pieces; relative error below 1e-13, test_models checks 1e-12 against scipy).
_EXP1_T_STEP = 1.0 / 512
_EXP1_T_LO = -40.0
#: From here on the continued fraction of depth _EXP1_CF_DEPTH is exact to rounding.
_EXP1_CF_Z = 50.0
_EXP1_CF_DEPTH = 8


def _scaled_exp1_cf(z: np.ndarray, depth: int) -> np.ndarray:
    """exp(z) E1(z) = 1/(z+1- 1/(z+3- 4/(z+5- ...))) (even contraction), to `depth`."""
    t = np.zeros_like(z)
    for k in range(depth, 0, -1):
        t = k * k / (z + (2 * k + 1) - t)
    return 1.0 / (z + 1.0 - t)


def scaled_exp1_exact(z) -> np.ndarray:
    """exp(z) E1(z) for z > 0 to rounding, at ~15x the cost of `scaled_exp1`: the series
    E1 = -gamma - ln z - sum_k (-z)^k / (k k!) below 1 (no cancellation there), the
    continued fraction of depth 120 above (converged to 1e-16 from z = 1 on). For the
    table's knots, and for the paper model, whose difference of two values cancels."""
    z = np.asarray(z, float)
    out = np.empty_like(z)
    lo = z < 1.0
    zs = z[lo]
    acc, term = np.zeros_like(zs), np.ones_like(zs)
    for k in range(1, 30):
        term = term * (-zs) / k
        acc += term / k
    out[lo] = np.exp(zs) * (-EULER_GAMMA - np.log(zs) - acc)
    out[~lo] = _scaled_exp1_cf(z[~lo], 120)
    return out


@functools.cache
def _scaled_exp1_table() -> np.ndarray:
    """Per-interval cubic coefficients (rows a, b, c, d) in the local variable s in [0, 1):
    Hermite through f = exp(z)E1(z) and df/dt = z f - 1 at the knots (no scipy: importing
    scipy.special costs more than a whole evaluation)."""
    n = int(math.ceil((math.log(_EXP1_CF_Z) - _EXP1_T_LO) / _EXP1_T_STEP))
    z = np.exp(_EXP1_T_LO + _EXP1_T_STEP * np.arange(n + 1))
    f = scaled_exp1_exact(z)
    d = (z * f - 1.0) * _EXP1_T_STEP
    f0, f1, d0, d1 = f[:-1], f[1:], d[:-1], d[1:]
    # one contiguous row per coefficient: four 1-D gathers and contiguous Horner steps are
    # faster than one gather of 4-wide rows and strided steps
    return np.ascontiguousarray(np.vstack(
        [f0, d0, 3.0 * (f1 - f0) - 2.0 * d0 - d1, 2.0 * (f0 - f1) + d0 + d1]))


def scaled_exp1(z) -> np.ndarray:
    """exp(z) * E1(z) for z > 0, without overflow (z up to 1e300) or NaN, vectorised.

    ln z in [-40, ln 50): a cubic Hermite table (5x faster than scipy's E1 and exp);
    z >= 50: a continued fraction; z < e^-40: -gamma - ln z (the rest is below 1e-16 relative).
    """
    z = np.asarray(z, float)
    table = _scaled_exp1_table()
    u = np.asarray(np.log(z))  # an array even for a 0-d z: the steps below work in place
    u -= _EXP1_T_LO
    u *= 1.0 / _EXP1_T_STEP
    np.clip(u, 0.0, np.nextafter(table.shape[1], 0.0), out=u)  # z >= 50, tiny z: fixed below
    i = u.astype(np.intp)
    u -= i
    out = np.asarray(np.take(table[3], i))  # an array for a 0-d z too (the fixes below)
    out *= u
    out += np.take(table[2], i)
    out *= u
    out += np.take(table[1], i)
    out *= u
    out += np.take(table[0], i)
    if z.size and z.max() >= _EXP1_CF_Z:
        big = z >= _EXP1_CF_Z
        out[big] = _scaled_exp1_cf(z[big], _EXP1_CF_DEPTH)
    if z.size and z.min() < math.exp(_EXP1_T_LO):
        tiny = z < math.exp(_EXP1_T_LO)
        out[tiny] = -EULER_GAMMA - np.log(z[tiny])
    return out


def ergodic_rate_bits(c) -> np.ndarray:
    """Exact E[log2(1 + c*zeta)], zeta ~ Exp(1): exp(1/c) E1(1/c) / ln 2 (0 for c = 0)."""
    c = np.asarray(c, float)
    if c.size and c.min() > 0:  # the common case: no masks
        out = scaled_exp1(1.0 / c)
        out *= 1.0 / LN2
        return out
    out = np.zeros_like(c)
    pos = c > 0
    out[pos] = scaled_exp1(1.0 / c[pos]) / LN2
    return out


def exact_bob_rate_bits(p_a_w, p_u_w, d_b_m2, c_ab, gamma0):
    """Bob's exact ergodic rate (Rayleigh ground link, interference treated as noise)."""
    return ergodic_rate_bits(np.asarray(p_a_w * c_ab / (p_u_w * gamma0 / d_b_m2 + 1.0), float))


def rate_reached_sinr(rate_bits) -> np.ndarray:
    """The SINR at which log2(1 + SINR) equals `rate_bits`: 2^R - 1."""
    return np.expm1(np.asarray(rate_bits, float) * LN2)


def exact_rate_reached_sinr(rate_bits) -> np.ndarray:
    """A SINR from which the exact ergodic rate is at least `rate_bits`: Euler's lower bound
    log2(1 + e^-gamma c) reaches it at c = (2^R - 1) e^gamma. An Eve at or above it has no
    secrecy against a Bob at `rate_bits`, so `evaluate_plan` skips her exact rate."""
    return rate_reached_sinr(rate_bits) / BOB_BOUND_FACTOR


def exact_eve_rate_bits(p_a_w, p_u_w, d_w_m2, c_aw, gamma0):
    """Eve's exact ergodic rate; eve_sinr is its Jensen upper bound."""
    return ergodic_rate_bits(np.asarray(eve_sinr(p_a_w, p_u_w, d_w_m2, c_aw, gamma0), float))


# ---- the seed paper's model (MODEL.md section 5) ---------------------------------------------
def paper_bob_gain(p_u_w, d_b_m2, c_ab, gamma0):
    """h_b[n] = gamma0 d_ab**(-psi) / (P_u gamma0 / D_b + 1)."""
    return c_ab / (p_u_w * gamma0 / d_b_m2 + 1.0)


def paper_rate_bits(h_b, p_a_w, y_e) -> np.ndarray:
    """R_paper per slot: E[(log2(1+h_b P) - log2(1+h_e P))^+], h_e ~ Exp(mean y_e).

    = (1/ln2) [ ln(1+h_b P) - exp(z) (E1(z) - E1(z + h_b/y_e)) ],  z = 1/(y_e P).
    exp(z) E1(z + c) is computed as exp(-c) * scaled_exp1_exact(z + c), so nothing overflows
    (the exact form: the difference cancels, up to 1e5-fold for small h_b / y_e).
    """
    h_b, p = np.broadcast_arrays(np.asarray(h_b, float), np.asarray(p_a_w, float))
    out = np.zeros(h_b.shape)
    pos = (p > 0) & (h_b > 0)
    hb, pp = h_b[pos], p[pos]
    z = 1.0 / (y_e * pp)
    c = hb / y_e
    eve_nats = scaled_exp1_exact(z) - np.exp(-c) * scaled_exp1_exact(z + c)
    out[pos] = np.maximum(0.0, np.log1p(hb * pp) - eve_nats) / LN2
    return out


def paper_rate_dhb(h_b, p_a_w, y_e) -> np.ndarray:
    """dR_paper/dh_b = P (1 - exp(-h_b/y_e)) / ((1 + h_b P) ln 2) >= 0 (MODEL.md section 5)."""
    h_b = np.asarray(h_b, float)
    p = np.asarray(p_a_w, float)
    return p * (-np.expm1(-h_b / y_e)) / ((1.0 + h_b * p) * LN2)


def paper_rate_dp(h_b, p_a_w, y_e) -> np.ndarray:
    """dR_paper/dP_a (bits), used by the concave P_a step of the `paper` objective.

    d/dP = F h_b/(1+h_b P) - (1/P) [F - z e^z (E1(z) - E1(z + h_b/y_e))],  F = 1 - e^{-h_b/y_e}.
    For tiny P the bracket cancels; the limit there is h_b F - y_e(...) ~ handled by a series.
    """
    h_b, p = np.broadcast_arrays(np.asarray(h_b, float), np.asarray(p_a_w, float))
    out = np.zeros(h_b.shape)
    pos = h_b > 0
    hb, pp = h_b[pos], np.maximum(p[pos], 0.0)
    F = -np.expm1(-hb / y_e)
    # Series at P = 0: E[(h_b - h_e)^+] = h_b - y_e F.
    d0 = hb - y_e * F
    tiny = pp * np.maximum(hb, y_e) < 1e-6
    res = np.empty_like(hb)
    res[tiny] = d0[tiny]
    big = ~tiny
    if np.any(big):
        hbb, pb, Fb = hb[big], pp[big], F[big]
        z = 1.0 / (y_e * pb)
        c = hbb / y_e
        bracket = Fb - z * (scaled_exp1_exact(z) - np.exp(-c) * scaled_exp1_exact(z + c))
        res[big] = Fb * hbb / (1.0 + hbb * pb) - bracket / pb
    out[pos] = np.maximum(res, 0.0) / LN2
    return out


def max_jam_ratio(dist_bob_eve_m, altitude_m) -> np.ndarray:
    """max over UAV ground positions q of D_b / D_w = (|q-b|^2 + H^2) / (|q-w|^2 + H^2).

    The jamming Eve receives relative to Bob's can grow by at most this factor, wherever the
    UAV flies (the maximum over the whole plane, so it also bounds the ellipse):
    (d^2 + 2H^2 + d sqrt(d^2 + 4H^2)) / (2H^2), d = |b - w|.
    """
    d = np.asarray(dist_bob_eve_m, float)
    h2 = float(altitude_m) ** 2
    return (d * d + 2 * h2 + d * np.sqrt(d * d + 4 * h2)) / (2 * h2)


def secrecy_impossible(c_aw, c_ab, dist_bob_eve_m, altitude_m) -> np.ndarray:
    """True where no plan gives Eve at w a positive secrecy rate in any slot.

    SINR_e / SINR_b = (c_aw / (e^-gamma c_ab)) (1 + J_b) / (1 + J_w) and
    (1 + J_w) / (1 + J_b) < max_jam_ratio, so an advantage c_aw / (e^-gamma c_ab) at least
    that large can never be overcome.
    """
    adv = np.asarray(c_aw, float) / (BOB_BOUND_FACTOR * c_ab)
    return adv >= max_jam_ratio(dist_bob_eve_m, altitude_m)
