"""Algorithm 1's loop (MODEL.md section 6): block coordinate ascent over P_a, P_u and Q
from one start, and the multistart screen over several starts."""
from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from ..errors import BlockStepError
from ..objectives import Objective
from .power import pa_step, pu_step
from .cvar import pa_step_cvar, pu_step_cvar, q_step_cvar
from .fleet import pu_step_fleet, q_step_fleet, q_step_paper_fleet
from .problem import MONOTONE_TOL, PHASE1_MAX_ITERATIONS, REWEIGHTED, Phase, ProblemData
from .result import IterationInfo, ProgressFn, Run, StopReason
from .starts import initial_point
from .trajectory import q_step, q_step_paper
from .worst import pa_step_worst, pu_step_worst, q_step_worst, q_step_worst_fleet

#: Iterations each start gets before only the best one goes on (the ranking after this many
#: iterations matched the final ranking in every Table I run we made; see docs/SOLVER.md).
SCREEN_ITERATIONS = 12
#: A screened start stops early once even this multiple of its recent gain per iteration,
#: kept up to SCREEN_ITERATIONS, leaves it below the best screened start (its gains shrink:
#: the measured ones never grew by half over a screen; see docs/SOLVER.md, "Speed").
SCREEN_DROP_FACTOR = 2.0
#: Halvings of a re-weighted objective's step towards the current iterate before it is dropped.
RISK_BACKTRACKS = 6
#: Proximal weight of the Q step (keeps a step near the iterate where the minorant is tight).
Q_PROXIMAL = 1e-5

Iterate = tuple[np.ndarray, np.ndarray, np.ndarray]
#: A block step returns the new iterate, or the current one (the same values) when it cannot
#: improve; None means the step is missing or broken and is an error (BlockStepError).
BlockStep = Callable[[ProblemData, np.ndarray, np.ndarray, np.ndarray, Phase], Iterate]


def _need(x, block: str, d: ProblemData):
    if x is None:
        raise BlockStepError(f"solver: the {block} step of objective {d.objective} returned "
                             "no point (a step that cannot improve returns the current one)")
    return x


def _source_power(d: ProblemData, q, pa, pu, phase: Phase) -> Iterate:
    if phase is Phase.LOWER_BOUND:
        return q, pa, pu  # keep Alice on: with P_a = 0 every proxy is 0, a dead end
    step = {Objective.WORST: pa_step_worst, Objective.CVAR: pa_step_cvar}.get(d.objective,
                                                                              pa_step)
    return q, _need(step(d, q, pa, pu, phase), "source_power", d), pu


def _jam_power(d: ProblemData, q, pa, pu, phase: Phase) -> Iterate:
    # worst and cvar: one step for any K; the others: a fleet's all K x N powers in one block.
    step = {Objective.WORST: pu_step_worst, Objective.CVAR: pu_step_cvar}.get(
        d.objective, pu_step_fleet if d.k > 1 else pu_step)
    return q, pa, _need(step(d, q, pa, pu, phase), "jam_power", d)


def _trajectory(d: ProblemData, q, pa, pu, phase: Phase) -> Iterate:
    if d.k > 1:  # all K paths in one program (solver/fleet.py)
        step = {Objective.PAPER: q_step_paper_fleet, Objective.WORST: q_step_worst_fleet,
                Objective.CVAR: q_step_cvar}.get(d.objective, q_step_fleet)
    else:
        step = {Objective.PAPER: q_step_paper, Objective.WORST: q_step_worst,
                Objective.CVAR: q_step_cvar}.get(d.objective, q_step)
    return _need(step(d, q, pa, pu, Q_PROXIMAL, phase), "trajectory", d), pa, pu


def moved(cur: Iterate, cand: Iterate) -> bool:
    """Whether a block step changed the iterate (False: it could not improve)."""
    return not all(np.array_equal(a, b) for a, b in zip(cur, cand))


#: The blocks of one iteration, in order, by the names their times are reported under.
BLOCKS: tuple[tuple[str, BlockStep], ...] = (
    ("source_power", _source_power), ("jam_power", _jam_power), ("trajectory", _trajectory))


def ascent(d: ProblemData, init: str | tuple[str, Iterate], progress: ProgressFn | None,
           should_stop: Callable[[], bool] | None, label: str,
           max_iterations: int | None = None, beat_bps_hz: float | None = None) -> Run:
    """Run the block steps from `init` (a start's text, or a name and an iterate) until the
    relative change of the true objective is below rel_tol, or the iteration limit; or, with
    `beat_bps_hz`, until the run cannot reach that objective by the limit (`hopeless`)."""
    if isinstance(init, tuple):
        init_name, (q, pa, pu) = init
    else:
        init_name = init
        q, pa, pu = initial_point(d, init)
    f_true = d.objective_value(q, pa, pu)
    history = [f_true]
    # A start with zero secrecy is flat for max(0, .): climb a lower bound first.
    phase = Phase.LOWER_BOUND if d.objective != Objective.PAPER and f_true <= 0.0 else Phase.TRUE
    f = d.objective_value(q, pa, pu, phase)
    times: dict[str, list[float]] = {name: [] for name, _ in BLOCKS}
    moves = {name: 0 for name, _ in BLOCKS}
    stop, message, it = StopReason.MAX_ITERATIONS, "", 0
    sc = d.sc
    f_prev = f
    max_it = sc.max_iterations if max_iterations is None else max_iterations
    for it in range(1, max_it + 1):
        if should_stop is not None and should_stop():
            stop, message = StopReason.STOPPED, "stopped on request"
            it -= 1  # the iterations done
            break
        (q, pa, pu), f, step_t = iteration(d, (q, pa, pu), f, phase, moves)
        for name, dt in step_t.items():
            times[name].append(dt)
        if phase is Phase.LOWER_BOUND:
            f_true = d.objective_value(q, pa, pu)
            proxy_rel = abs(f - f_prev) / max(abs(f), 1e-300)
            if f_true > 0.0 or proxy_rel < sc.rel_tol or it >= PHASE1_MAX_ITERATIONS:
                phase = Phase.TRUE  # secure everywhere protectable (or stuck): climb the true one
                f = f_true
        else:
            f_true = f
        prev = history[-1]
        history.append(f_true)
        rel = (abs(f_true - prev) / max(abs(f_true), 1e-300) if f_true != 0
               else (0.0 if prev == 0 else math.inf))
        if progress is not None:
            progress(IterationInfo(it, f_true, rel, step_t, label))
        if rel < sc.rel_tol and phase is Phase.TRUE:
            stop = StopReason.CONVERGED
            message = f"relative change {rel:.2e} < rel_tol {sc.rel_tol:g}"
            break
        if beat_bps_hz is not None and it < max_it and hopeless(history, max_it - it,
                                                                beat_bps_hz):
            message = (f"dropped from the screen after {it} iterations: it cannot reach "
                       f"{beat_bps_hz:.6g} bps/Hz by iteration {max_it}")
            break
        f_prev = f
    else:
        message = f"reached max_iterations = {max_it}"
    return Run(q, pa, pu, d.objective_value(q, pa, pu), history, times, stop, message, it,
               init_name, moves=moves)


def hopeless(history: list[float], left: int, beat: float) -> bool:
    """Whether a run whose true objective went through `history` stays below `beat` in
    `left` more iterations, gaining SCREEN_DROP_FACTOR times its larger last gain in each.
    Only once its last three values are positive: a lower-bound phase's jumps say nothing."""
    if len(history) < 3 or min(history[-3:]) <= 0.0:
        return False
    gain = max(history[-1] - history[-2], history[-2] - history[-3], 0.0)
    return history[-1] + SCREEN_DROP_FACTOR * left * gain < beat


def iteration(d: ProblemData, x: Iterate, f: float, phase: Phase,
              moves: dict[str, int] | None = None) -> tuple[Iterate, float, dict[str, float]]:
    """One pass of the block steps from `x` (objective `f` in `phase`): each candidate is
    taken if it is feasible and does not lower the objective beyond round-off. Counts in
    `moves` the blocks that changed the iterate. Returns (iterate, objective, step times)."""
    q, pa, pu = x
    step_t: dict[str, float] = {}
    for name, block in BLOCKS:
        t0 = time.perf_counter()
        if d.objective in REWEIGHTED:
            d.set_step_weights(q, pa, pu, phase)
        cand: Iterate | None = block(d, q, pa, pu, phase)
        if not moved((q, pa, pu), cand):
            cand = None  # the step could not improve: nothing to check
        if cand is not None and not d.feasible(*cand):
            cand = None  # never step to a point that breaks a constraint
        if cand is not None and d.objective in REWEIGHTED:
            cand = _backtrack(d, (q, pa, pu), cand, f, phase)
        if cand is not None:
            fc = d.objective_value(*cand, phase)
            # Each step maximizes a minorant that is tight at the current point, so the
            # objective cannot fall; if round-off says otherwise, keep the iterate.
            if fc >= f - MONOTONE_TOL * max(1.0, abs(f)):
                q, pa, pu = cand
                f = fc
                if moves is not None:
                    moves[name] += 1
        step_t[name] = time.perf_counter() - t0
    return (q, pa, pu), f, step_t


def _backtrack(d: ProblemData, cur: Iterate, cand: Iterate, f: float, phase: Phase
               ) -> Iterate | None:
    """A re-weighted objective's step maximizes the weighted secrecy with its slope weights,
    an ascent direction but not a minorant: halve the step towards the current iterate (the
    feasible set is convex) until the objective does not fall."""
    for k in range(RISK_BACKTRACKS + 1):
        frac = 0.5 ** k
        trial = tuple(c + frac * (n - c) for c, n in zip(cur, cand))
        if d.objective_value(*trial, phase) >= f - MONOTONE_TOL * max(1.0, abs(f)):
            return trial  # type: ignore[return-value]
    return None


def multistart(d: ProblemData, inits: list, progress: ProgressFn | None,
               should_stop: Callable[[], bool] | None, jobs: int = 1) -> list[Run]:
    """Screen every start for SCREEN_ITERATIONS, then continue the best to convergence.
    A start that cannot beat the best one screened before it by then stops early
    (`hopeless`): the same start leads as with every start screened in full.

    The first start always runs (a stop request then returns it at once), so there is
    always a plan; the best run comes first. `jobs` >= 2 (without `should_stop`): the
    later starts are screened in a second process while this one continues the first start
    (`_multistart_two`), with the same runs, statuses and progress as one process."""
    if len(inits) == 1:
        name = inits[0] if isinstance(inits[0], str) else inits[0][0]
        return [ascent(d, inits[0], progress, should_stop, f"start 1/1 ({name})")]
    if jobs >= 2 and should_stop is None:
        import multiprocessing  # only here: ~15 ms of imports a one-process plan need not pay

        if "fork" in multiprocessing.get_all_start_methods():
            return _multistart_two(d, inits, progress, multiprocessing.get_context("fork"))
    screened = _screen(d, inits, [], progress, should_stop)
    lead = max(screened, key=lambda r: r.f)
    if lead.converged or lead.stop is StopReason.STOPPED:
        return screened
    return _finish(screened, lead, _continue(d, lead, progress, should_stop))


def _screen(d: ProblemData, inits: list, screened: list[Run], progress: ProgressFn | None,
            should_stop: Callable[[], bool] | None, upto: int | None = None) -> list[Run]:
    """Screen the starts after those in `screened` up to start `upto` (all by default; in
    order, each against the best before it); returns `screened` with them."""
    for i in range(len(screened), len(inits) if upto is None else upto):
        ini = inits[i]
        if i and should_stop is not None and should_stop():
            break
        name = ini if isinstance(ini, str) else ini[0]
        best = max((r.f for r in screened), default=None)
        screened.append(ascent(d, ini, progress, should_stop,
                               f"screen {i + 1}/{len(inits)} ({name})", SCREEN_ITERATIONS, best))
    return screened


def _continue(d: ProblemData, lead: Run, progress: ProgressFn | None,
              should_stop: Callable[[], bool] | None) -> Run:
    """The lead's ascent on to the iteration limit, its history and times joined to its
    screen's (`lead` itself is not changed)."""
    more = ascent(d, (lead.init, (lead.q, lead.pa, lead.pu)), progress, should_stop,
                  f"best start ({lead.init})", d.sc.max_iterations - lead.nit)
    more.history = lead.history + more.history[1:]
    more.times = {k: lead.times[k] + v for k, v in more.times.items()}
    more.nit += lead.nit
    if more.stop is StopReason.MAX_ITERATIONS:
        more.message = f"reached max_iterations = {d.sc.max_iterations}"
    return more


def _finish(screened: list[Run], lead: Run, more: Run) -> list[Run]:
    for r in screened:
        r.screened_only = r is not lead
    return [more] + [r for r in screened if r is not lead]


def _add_statuses(into: dict[str, int], more: dict[str, int]) -> None:
    """Clarabel's status counts of later solves into `into`: a new status comes after the
    ones seen before, as in one process."""
    for k, v in more.items():
        into[k] = into.get(k, 0) + v


def _screen_child(d: ProblemData, inits: list, first: Run, conn) -> None:
    """The second process of _multistart_two: screens the starts after the first (the same
    data: a fork), and sends back their runs, its solves' statuses and its progress."""
    try:
        d.conic_statuses = {}
        infos: list = []
        runs = _screen(d, inits, [first], infos.append, None)[1:]
        conn.send(("ok", runs, d.conic_statuses, infos))
    except BaseException as e:  # noqa: BLE001 - any failure is the parent's to raise
        try:
            conn.send(("error", e, None, None))
        except Exception:  # an exception that does not pickle
            conn.send(("error", RuntimeError(f"{type(e).__name__}: {e}"), None, None))
    finally:
        conn.close()


def _multistart_two(d: ProblemData, inits: list, progress: ProgressFn | None, ctx
                    ) -> list[Run]:
    """multistart on two processes, with multistart's result. The first start is screened
    here; then a fork screens the others (each against the best before it, the first's
    result included: the same runs) while this process continues the first start, which
    leads unless a later start beats it (then its continuation is dropped and the lead's
    is run here, as in one process). Every step is a deterministic function of its inputs,
    so each run is the one-process run to the bit; the status counts are added in the
    one-process order, and the progress of the later starts and of the continuation is
    passed on in that order once the fork is done (so the continuation's lines come late)."""
    first = _screen(d, inits, [], progress, None, upto=1)[0]
    recv, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_screen_child, args=(d, inits, first, send), daemon=True)
    child.start()
    send.close()
    try:
        before = dict(d.conic_statuses)
        spec, spec_statuses, spec_infos, spec_error = None, {}, [], None
        if not (first.converged or first.stop is StopReason.STOPPED):
            d.conic_statuses = {}
            try:
                spec = _continue(d, first, spec_infos.append, None)
            except Exception as e:  # raised only if the first start leads (as in one process)
                spec_error = e
            spec_statuses = d.conic_statuses
        kind, runs, statuses, infos = recv.recv()
        child.join()
    finally:
        if child.is_alive():
            child.terminate()
        recv.close()
    if kind != "ok":
        raise runs
    d.conic_statuses = before
    _add_statuses(d.conic_statuses, statuses)
    if progress is not None:
        for info in infos:
            progress(info)
    screened = [first] + runs
    lead = max(screened, key=lambda r: r.f)
    if lead.converged or lead.stop is StopReason.STOPPED:
        return screened
    if lead is first:
        if spec_error is not None:
            raise spec_error
        _add_statuses(d.conic_statuses, spec_statuses)
        if progress is not None:
            for info in spec_infos:
                progress(info)
        more = spec
    else:
        more = _continue(d, lead, progress, None)
    return _finish(screened, lead, more)
