"""The fleet's path step for `expected` and `known` (issue 18 items 2 and 7) against the
independent cvxpy formulation of its SCA program in test/fleetref.py (written from
docs/SOLVER.md, "A fleet", and MODEL.md section 8): the conic layout the solver builds (each
Bob cone in the units of its own D0, the separation rows it leaves out where the vehicles
cannot reach them) may change for speed, the optimum of the program may not. Tolerances as
in test_block_steps.py (the solver stops at Clarabel gaps of 1e-8, cvxpy here at 1e-10).
"""
import numpy as np
import pytest

import blockref as br
import fleetref as fr
from uavjam_ros import baselines
from uavjam_ros.planfile import check_fleet_constraints
from uavjam_ros.scenario import Scenario
from uavjam_ros.solver.fleet import FleetData, q_step_fleet
from uavjam_ros.solver.problem import Phase

TOL_ABS, TOL_REL = 1e-9, 1e-7
#: N = 6 slots of 40 s on the Table I geometry, two vehicles 60 m apart at different heights.
SC = Scenario().replace(flight_time_s=240.0, slot_s=40.0, opt_sample_points=8, separation_m=45.0,
                        uavs=[{"uav_start_m": [-100.0, 100.0], "uav_end_m": [500.0, 100.0]},
                              {"uav_start_m": [-100.0, 160.0], "uav_end_m": [500.0, 160.0],
                               "altitude_m": 80.0}])
#: N = 16 slots of 10 s (30 m a slot), vehicles 200 m apart at the ends and 40 m in the
#: middle: the separation rows of the first and last two slots hold wherever the vehicles can
#: reach, and the path step leaves them out (rows of the middle bind).
SC_FAR = Scenario().replace(flight_time_s=160.0, slot_s=10.0, opt_sample_points=8,
                            separation_m=44.0,
                            uavs=[{"uav_start_m": [0.0, 100.0], "uav_end_m": [300.0, 100.0]},
                                  {"uav_start_m": [0.0, 300.0], "uav_end_m": [300.0, 300.0],
                                   "altitude_m": 80.0}])
EVE = (300.0, 70.0)
#: id: (scenario, lateral bends of the two vehicles towards each other (m), objective, Eve)
CASES = {"table1-expected": (SC, (10.0, 8.0), "expected", None),
         "table1-known": (SC, (10.0, 8.0), "known", EVE),
         "far-apart-expected": (SC_FAR, (80.0, 80.0), "expected", None)}


def iterate(sc, bends):
    """A feasible, generic iterate: bent paths closing in on each other, uneven powers, one
    silent slot per vehicle, every pair above the separation (and its margin)."""
    n = sc.n_slots
    bend = np.sin(np.pi * np.arange(1, n) / n)
    q = np.stack([baselines.straight_path(sc.vehicle(k)) for k in range(sc.k)])
    q[0, :-1, 1] += bends[0] * bend
    q[1, :-1, 1] -= bends[1] * bend
    pa = 1.0 + 0.4 * np.sin(1.7 * np.arange(n))
    pa *= sc.source_power_avg_w / pa.mean()
    pu = 1e-3 * np.array([1.0 + np.cos(1.3 * np.arange(n)), 1.0 + np.sin(0.9 * np.arange(n))])
    pu[0, n // 2 + 1] = pu[1, 2] = 0.0
    rep = check_fleet_constraints(sc, q, pa, pu)
    assert rep.ok and rep.min_separation_m > sc.separation_m + 2 * fr.SEP_MARGIN_M, rep
    return q, pa, pu


def separation_slack(c: fr.FleetCase, new) -> float:
    """The smallest slack of the separation tangents (fleetref.q_limits' rows) at `new`."""
    dz2 = ((c.h[1] - c.h[0]) / br.L_M) ** 2
    need = ((c.sc.separation_m + fr.SEP_MARGIN_M) / br.L_M) ** 2 - dz2
    d0 = (c.q[1] - c.q[0])[:-1] / br.L_M
    dq = (new[1] - new[0])[:-1] / br.L_M
    return float((2 * (d0 * dq).sum(axis=1) - (d0 ** 2).sum(axis=1) - need).min())


def close(a, b):
    return abs(a - b) <= TOL_ABS + TOL_REL * max(abs(a), abs(b))


@pytest.mark.parametrize("case", CASES)
def test_path_step_reaches_the_cvxpy_optimum_of_its_program(case):
    """The step's paths are feasible and score, by the reference, cvxpy's optimum of the
    same program (N times the mean carries rho/2 |q - q0|^2, as for one UAV); the separation
    binds at cvxpy's optimum on these cases, so a separation row left out that can bind, or a
    cone mis-scaled, fails here."""
    sc, bends, objective, eve = CASES[case]
    d = FleetData(sc, objective, eve)
    q, pa, pu = iterate(sc, bends)
    c = fr.FleetCase(sc, d.points.copy(), d.prior_weights.copy(), q, pa, pu)
    assert np.array_equal(c.active(), d.active(d.state(q, pa, pu), pa, pu, Phase.TRUE))
    new = q_step_fleet(d, q, pa, pu, br.RHO_Q, Phase.TRUE)
    assert check_fleet_constraints(sc, new, pa, pu).ok
    prox = br.RHO_Q / c.n
    opt, best = fr.solve_block(c, "q", "mean", proximal=prox)
    got = fr.block_value(c, "q", "mean", new, proximal=prox)
    assert close(got, opt), (got, opt, got - opt)
    assert got > fr.block_value(c, "q", "mean", q, proximal=prox) + 1e-6  # a real step
    assert separation_slack(c, best) < 1e-6  # the separation binds
