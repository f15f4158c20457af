"""The kinematic plan (paper Steps 1-3): multiple shooting on ``K`` segments from the starts
(:mod:`starts`), all in one batch, first at a coarse step count per segment, then the distinct converged
optima refined at the requested step count; the lowest cost wins (:func:`solve_kinematic`).  Goals symmetric
or nearly symmetric about body x are solved from the extremals of :mod:`symmetric`.  :class:`Budget`: the
deadline and the cancel request of one ``plan()`` call.

Why multiple shooting for every goal: the heading of an underactuated extremal is a saddle of a
pendulum-like equation with rate ``~ |dr| sqrt(c_u / c_turn)`` (20-50 on 30 m goals with unit
weights), so the sensitivity of ``g(1)`` to ``mu(0)`` is about ``exp(lambda)``, beyond double
precision: single shooting cannot even represent the answer to 1e-9.  On ``K`` segments it is
``exp(lambda / K)``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from auv_msgs_py import se3

from .integrators import split_applies
from .multiple_shooting import SolveInterrupted, refine_chord, refine_valley, solve_multiple
from .plan_assembly import assemble, choose_segments, plan_from
from .plan_inputs import MAX_SEGMENTS
from .plan_result import Plan, PlanningError, goal_text
from .shooting import euler_error
from .starts import chord_roll, initial_guesses, isotropic, joint_times, stiffness, turn_angles
from .symmetric import Solution, orbit_seeds, solve_symmetric, symmetric_part
from .warm_start import warm_solve

__all__ = ['Budget', 'solve_kinematic']


class Budget:
    """The deadline and the cancel request of one ``plan()`` call (checked once per LM iteration)."""

    def __init__(self, t_start: float, max_time: float | None, cancel):
        self.t_start = t_start
        self.max_time = max_time
        self.deadline = None if max_time is None else t_start + max_time
        if cancel is not None and not callable(cancel):
            ev = cancel
            cancel = ev.is_set             # a threading.Event (or anything with is_set())
        self.cancel = cancel
        self.best_residual = np.inf

    def expired(self) -> bool:
        return ((self.deadline is not None and time.perf_counter() > self.deadline)
                or (self.cancel is not None and bool(self.cancel())))

    def check(self) -> None:
        if self.expired():
            raise SolveInterrupted(self.best_residual, 0)


def _distinct(ms: np.ndarray, costs: np.ndarray, rtol: float = 1e-5) -> list[int]:
    keep: list[int] = []
    for i in np.argsort(costs):
        if not any(np.linalg.norm(ms[i] - ms[j]) <= rtol * (1.0 + np.linalg.norm(ms[j])) for j in keep):
            keep.append(int(i))
    return keep


def _concat(a, b):
    """Join two :class:`MultipleShootingResult` along the starts."""
    return type(a)(**{f: np.concatenate([getattr(a, f), getattr(b, f)]) for f in
                      ('m', 'joints', 'residual_norm', 'cost', 'iterations', 'converged')})


def _weight_homotopy(D, c, s_j, n, integrator, tol, max_iter, solve_kw=None):
    """Fully actuated, anisotropic weights: continue from the product-metric optimum (weights
    ``(a,a,a,b,b,b)``, geometric means; exact closed form) to ``c`` along ``c_t = c_iso^(1-t) c^t``,
    warm-starting multiple shooting at each step (step in t halved on failure, grown on success)."""
    a, b = np.exp(np.mean(np.log(c[:3]))), np.exp(np.mean(np.log(c[3:])))
    c_iso = np.array([a, a, a, b, b, b])
    _, m, G = initial_guesses(D, c_iso, 'full', s_j)
    t, dt, its = 0.0, 0.25, 0
    res = None
    while t < 1.0:
        t_new = min(1.0, t + dt)
        c_t = c_iso ** (1.0 - t_new) * c ** t_new
        r = solve_multiple(m, G, 1.0 / c_t, n, integrator, s_j, tol=tol if t_new == 1.0 else 1e-6,
                           max_iter=max(20, max_iter // 3), **(solve_kw or {}))
        its += int(r.iterations[0])
        if r.converged[0]:
            t, m, G, res = t_new, r.m, r.joints, r
            dt *= 1.5
        else:
            dt *= 0.5
            if dt < 1.0 / 128:
                return None
    res.iterations = np.array([its])
    return res


def _x_symmetric(D, c, actuation, eps=1e-3) -> bool:
    """Underactuated, ``c_q = c_r`` and ``D`` (nearly) invariant under conjugation by ``Rx``."""
    if actuation == 'full' or abs(float(c[4]) - float(c[5])) > 1e-9 * abs(float(c[5])):
        return False
    w = se3.so3_log(D[:3, :3])
    # no roll at all: the extremal is a fixed point of the symmetry (straight run), not an orbit
    return bool(abs(w[0]) > eps and np.linalg.norm(w[1:]) <= eps
                and np.linalg.norm(D[1:3, 3]) <= eps * (1.0 + abs(D[0, 3])))


# refine (at the full step count) only the coarse optima within this fraction of the cheapest one:
# the coarse costs are within ~1e-6 of the refined ones (RKMK4 at 2 steps per segment)
_REFINE_BAND = 1e-3
# the coarse pass could stop a start whose residual has not halved in this many iterations; measured
# on 100 random-weight goals, 20 lost the cheapest family on 4 and the only converging start on 2
# (stiff weights make Levenberg-Marquardt slow but steady), so it stays off in the general path
_STALL = None
# Levenberg-Marquardt damping factors (after an accepted, a rejected step) on the fallback segmentations:
# the goals that reach them (stiff, anisotropic turning weights) creep along curved valleys, accepting
# every other step; (1/3, 2) instead of (0.2, 8) took 40 % fewer iterations to the same extremals there
# (as the default everywhere it changed the optima reached on 16 of the 28 symmetric sweep goals)
_FALLBACK_DAMPING = (1.0 / 3.0, 2.0)
# chord roll (rad) from which a failed first attempt is followed by the loop-then-run starts
_ROLL_FIRST = math.radians(30.0)
# goals whose attitude changes by more than this (rotation angle of D): the basic starts that did not
# converge on the first segmentation run again on twice the segments even when another one converged, and
# the cheaper plan wins (issue 18: there the segmentation decides which family a start reaches; unit_3 of
# benchmarks/plan_sweep.py: 'backward' 975.40 on 32 segments where 'forward' failed, 'forward' 960.13 on 64;
# the 3 goals of 220 random ones that this made cheaper turn by 118-164 deg, and below 110 deg none did)
_FINER_ANGLE = math.radians(110.0)
_FINER_STALL, _FINER_ITER = 10, 40
# ... and only the starts that ended at least this far from converging there (the six that reached a cheaper
# family on 64 segments ended at 0.031-0.17; of the nine that found nothing, seven at 0.002-0.017)
_FINER_FROM = 0.02
_FOUND = ('m_f', 'G_f', 'nrm_f', 'cost_f', 'conv_f', 'keep', 'names', 'skipped', 'res', 's_j', 'n', 'K', 'steps',
          'it_f', 'okf', 'n_coarse', 'n_coarse_optima', 'ok')


def solve_kinematic(g0, gd, c, cinv, actuation, integrator, steps, auto_steps, seg_wanted, mesh, tol, max_iter, cfg,
                    budget: Budget, x_sym_mode: bool = True, auto_integrator: bool = False, split_K: int | None = None,
                    warm_start=None, auto_mesh: bool = False, max_attempts: int = 3,
                    stall: int | None = _STALL) -> Plan:
    """The kinematic plan (paper Steps 1-3): multiple shooting from the starts, lowest cost wins."""
    t_start = budget.t_start
    if warm_start is not None:
        warm = warm_solve(g0, gd, c, cinv, actuation, integrator, steps, seg_wanted, mesh, tol, max_iter, cfg,
                          budget, warm_start)
        if warm is not None:
            return warm
    D = se3.inverse(g0) @ gd
    if x_sym_mode and actuation != 'full' and split_applies(cinv):
        p = _solve_about_x(g0, gd, D, c, cinv, actuation, None if auto_integrator else integrator,
                           None if auto_steps else steps, seg_wanted, mesh, auto_mesh, tol, max_iter, cfg, budget)
        if p is not None:
            return p
    lam = stiffness(D, c, actuation)
    # Far goals: the residual's round-off floor grows with the distance (a 100 km run stalls at
    # ~2.5e-10), so the tolerance is relative beyond 100 m: tol x max(1, |dr| / 100 m).
    tol_given = tol
    tol = tol * max(1.0, float(np.linalg.norm(D[:3, 3])) / 100.0)
    prev_K = None
    # Attempts: the configured segmentation, then twice as many segments (shorter segments are
    # better conditioned: the sensitivity per segment is about exp(lambda / K)).
    best_nrm = np.inf
    base_steps = steps
    ok = okf = np.zeros(0, dtype=int)
    # Stiff goals (large lambda: long, heavy surge weight, light turning weights) need more
    # segments (sensitivity ~ exp(lambda / K) per segment) and, when the step count is not given,
    # more steps (>= 4 per segment, boundary layers of width ~ 1/lambda).
    # (Capped so that the doubling attempts stay within MAX_SEGMENTS: a 2 km goal, lambda ~ 2000,
    # plans in about 2 s with K ~ lambda / 2 at the first attempt; a cap of 256 took minutes.)
    seg0 = max(seg_wanted, int(min(MAX_SEGMENTS // 2, math.ceil(lam / 2.0)))) if auto_steps else seg_wanted
    # Goals symmetric about body x (rotation Rx(phi), translation along x) with c_q = c_r: every
    # rotation of an extremal about x is again one, the shooting Jacobian is singular along that
    # orbit and the discrete system has a residual floor of the size of the discretisation error
    # (measured, rkmk4, roll 20 deg in place: 5.8e-10 at 4 steps per segment, 1.8e-11 at 8), so
    # when the step count is ours, take more steps per segment there.
    x_sym = x_sym_mode and _x_symmetric(D, c, actuation)
    # a large roll about the chord: the loop-then-run starts when the basic ones fail
    # (only for goals roughly ahead, both end turns < 90 deg: with the goal facing back along the chord
    # the roll about it is an artefact of how the end turn is chosen, and its loop-then-run start
    # converged to a costlier family than the fallback's, 10 m along x with 180 deg yaw: 259.8 vs 144.0)
    roll_first = actuation != 'full' and chord_roll(D) >= _ROLL_FIRST and \
        float(np.linalg.norm(D[:3, 3])) > 1e-6 and max(turn_angles(D, 1.0)) < 0.5 * math.pi
    base_integrator = integrator
    exact_start = actuation == 'full' and isotropic(c)     # the start is the continuous optimum
    solve_kw = {'deadline': budget.deadline, 'cancel': budget.cancel}

    def no_plan(msg):
        # the symmetric-goal settings failed: the general settings, as a last resort
        if x_sym:
            p = solve_kinematic(g0, gd, c, cinv, actuation, base_integrator, None if auto_steps else base_steps,
                                auto_steps, seg_wanted, mesh, tol, max_iter, cfg, budget, x_sym_mode=False)
            p.solve_time_s = time.perf_counter() - t_start
            return p
        if _x_symmetric(D, c, actuation):
            msg += ('; the goal is symmetric about body x (its residual floor is the discretisation error: '
                    "use 'rkmk4' and the default step count, or more steps)")
        raise PlanningError(msg)

    if steps is None:
        steps = cfg['steps']
        base_steps = steps
    per_seg = 4
    # Goals symmetric about body x: RKMK4 lets the roll costate mu_p (the Noether momentum of that
    # symmetry, exactly constant along the true extremals) drift by O(h^4), so the discrete system
    # has no exact solution (residual floor ~ the drift).  The Lie-Poisson splitting 'split4'
    # conserves mu_p to round-off: when the integrator is ours, it is used there.
    # exactly symmetric goals only: near-symmetric ones keep RKMK4 (their families are the general ones')
    split = x_sym and auto_integrator and split_applies(cinv) and _x_symmetric(D, c, actuation, eps=1e-9)
    if split and auto_steps and split_K is None:
        # which family of symmetric extremals the starts reach depends on the segmentation (10 m +
        # 30 deg roll: 122.14 on 32 segments, 124.85 on 64; + 90 deg roll: 174.82 on 32, 164.59 on 64):
        # with the roll floor gone both converge quickly, so solve on both and keep the cheaper
        best, err = None, None
        for kk in (seg_wanted, 2 * seg_wanted):
            try:
                pk = solve_kinematic(g0, gd, c, cinv, actuation, integrator, None, True, seg_wanted, mesh, tol_given,
                                     max_iter, cfg, budget, x_sym_mode=x_sym_mode, auto_integrator=True, split_K=kk)
            except SolveInterrupted:
                if best is None:
                    raise
                break
            except PlanningError as e:
                err = e
                continue
            if best is None or pk.cost < best.cost:
                best = pk
        if best is None:
            return no_plan(str(err))
        best.solve_time_s = time.perf_counter() - t_start
        return best
    if split:
        integrator = 'split4'
        per_seg = 8 if auto_steps else per_seg       # its error constant is ~10x RKMK4's: 8 steps/segment
        if split_K is not None:
            seg0 = max(seg0, split_K)
    elif auto_steps and x_sym:
        # with a run along x the floor is larger (roll 30 deg, 10 m: 3.8e-8, 1.2e-9 at 8, 16 steps)
        per_seg = 8 if np.linalg.norm(D[:3, 3]) < 0.05 else 32
    levels = sorted({min(MAX_SEGMENTS, f * seg0) for f in (1, 2, 4)})[:max_attempts]
    # stages: the basic starts; for a large chord roll, the loop-then-run starts on the same segments
    # (only when the basic ones failed: in 60 random goals they never beat them, and adding them to the
    # first batch tripled the median time); then more segments with every start variant.
    # Underactuated, not symmetric about x: on each finer segmentation the basic starts alone first, the
    # other variants only when none of them converges (the 22 fallbacks among 120 random-weight goals,
    # benchmarks/plan_sweep.py --weights 120: the same optima, to 4e-14, one 4.8 % cheaper; a basic start
    # reached the cheapest family in 20 of the 19-start batches, and ran ~6x cheaper alone)
    basic_first = actuation != 'full' and not x_sym and not split
    stages = [(levels[0], 'basic')] + ([(levels[0], 'roll')] if roll_first else [])
    if basic_first and len(levels) > 1 and np.linalg.norm(se3.so3_log(D[:3, :3])) >= _FINER_ANGLE:
        stages.append((levels[1], 'basic-finer'))
    for k in levels[1:]:
        stages += [(k, 'basic-more'), (k, 'extra')] if basic_first else [(k, 'extra')]
    found, failed_first = None, set()    # the cheapest converged stage; the basic starts that failed first
    try:
        for stage_i, (want, stage) in enumerate(stages):
            if stage == 'basic-finer' and found is None:
                continue
            if found is not None and stage != 'basic-finer':
                continue
            attempt = levels.index(want)
            if auto_steps:
                K = want
                steps = max(base_steps, per_seg * K)
                steps = -(-steps // K) * K
            else:
                K = choose_segments(steps, want)
            if stage in ('extra', 'basic-more', 'basic-finer') and K == prev_K:
                continue
            budget.check()
            if stage != 'basic-more':        # its 'extra' stage follows on the same segments
                prev_K = K
            n = steps // K
            s_j = joint_times(K, lam, graded=(mesh == 'graded'))
            names, m0, G0 = initial_guesses(D, c, actuation, s_j, extra=stage == 'extra' or split, loop_first=x_sym,
                                            roll_first=stage == 'roll')
            if stage == 'basic-finer':
                pick = [i for i, nm in enumerate(names) if nm in failed_first]
                if not pick:
                    continue
                names, m0, G0 = [names[i] for i in pick], m0[pick], G0[pick]
            if stage == 'roll' or (stage == 'extra' and basic_first):
                if stage == 'roll':
                    pick = [i for i, nm in enumerate(names) if 'loop-roll' in nm]
                else:                   # the basic starts have just failed on these segments
                    tried = set(initial_guesses(D, c, actuation, s_j)[0])
                    pick = [i for i, nm in enumerate(names) if nm not in tried]
                if not pick:            # no run to roll before (an in-place goal): nothing new to try
                    continue
                names, m0, G0 = [names[i] for i in pick], m0[pick], G0[pick]
            budget.check()
            # coarse first pass (cheap), but never fewer than 32 steps over the horizon; x-symmetric
            # goals: the coarse steps' residual floor (~1e-6) is above the usual coarse tolerance
            n_coarse = n if exact_start else min(
                n, max(int(cfg['coarse_steps_per_segment']) * (4 if x_sym and not split else 1), -(-32 // K)))
            if stage == 'basic-finer':
                n_coarse = min(n, max(1, -(-32 // K)))      # a family search: one step a segment finds them
            tol_c = tol if n_coarse == n else (1e-6 if x_sym and not split else 1e-7)
            res = None
            if exact_start and stage_i == 0:
                # the closed-form optimum of the continuous problem: a chord refinement with the Jacobian
                # of a quarter of the steps reaches the discrete optimum in 2-3 residual evaluations
                res = refine_chord(m0, G0, cinv, n, integrator, s_j, jac_steps=max(1, n // 4), tol=tol)
                if not res.converged.all():
                    res = None
            if res is None:
                # the finer check looks for another family, not for any plan: a start that stalls there
                # or needs more than _FINER_ITER iterations is dropped (the three goals it made cheaper
                # converged in 16-25; without the cuts u_turn's failing starts took 4-5x the plan's time)
                finer = stage == 'basic-finer'
                res = solve_multiple(m0, G0, cinv, n_coarse, integrator, s_j, tol=tol_c,
                                     max_iter=_FINER_ITER if finer else max_iter * (1 + attempt),
                                     stall=_FINER_STALL if finer else stall,
                                     damping=_FALLBACK_DAMPING if attempt and not finer else None, **solve_kw)
            if actuation == 'full' and not isotropic(c):
                hom = _weight_homotopy(D, c, s_j, n_coarse, integrator, tol_c, max_iter, solve_kw)
                if hom is not None:
                    names = names + ['full-weight-homotopy']
                    res = _concat(res, hom)
            iters = res.iterations.copy()
            ok = np.flatnonzero(res.converged)
            if stage_i == 0:
                failed_first = {names[i] for i in np.flatnonzero(~res.converged & (res.residual_norm >= _FINER_FROM))}
            if ok.size == 0:
                finite = np.where(np.isfinite(res.residual_norm), res.residual_norm, np.inf)
                best_nrm = min(best_nrm, float(np.min(finite)))
                budget.best_residual = min(budget.best_residual, best_nrm)
                continue
            keep = ok[_distinct(res.m[ok], res.cost[ok])]
            if stage == 'basic-finer':
                # only a family cheaper than the plan in hand is worth refining (the coarse costs are within
                # ~1e-6 of the refined ones)
                keep = keep[res.cost[keep] < float(np.min(found['cost_f'][found['okf']])) * (1.0 - 1e-5)]
                if keep.size == 0:
                    continue
            n_coarse_optima = len(keep)
            if n_coarse != n:
                # only the coarse optima that can still be the cheapest after refinement
                band = res.cost[keep] <= np.min(res.cost[keep]) * (1.0 + _REFINE_BAND) + 1e-12
                skipped = keep[~band]
                keep = keep[band]
                # chord iterations with the coarse Jacobian first (one residual evaluation each), then
                # Levenberg-Marquardt at full resolution for any optimum that the chord did not finish
                ref = refine_chord(res.m[keep], res.joints[keep], cinv, n, integrator, s_j, jac_steps=n_coarse, tol=tol)
                redo = np.flatnonzero(~ref.converged)
                if redo.size:
                    lm = solve_multiple(ref.m[redo], ref.joints[redo], cinv, n, integrator, s_j, tol=tol,
                                        max_iter=max_iter, **solve_kw)
                    for f in ('m', 'joints', 'residual_norm', 'cost', 'converged'):
                        getattr(ref, f)[redo] = getattr(lm, f)
                    ref.iterations[redo] += lm.iterations
                m_f, G_f, nrm_f, cost_f, conv_f = ref.m, ref.joints, ref.residual_norm, ref.cost, ref.converged
                it_f = iters[keep] + ref.iterations
            else:
                skipped = keep[:0]
                m_f, G_f, nrm_f, cost_f, conv_f = res.m[keep], res.joints[keep], res.residual_norm[keep], \
                    res.cost[keep], res.converged[keep]
                it_f = iters[keep]
            okf = np.flatnonzero(conv_f)
            if okf.size == 0 and n_coarse != n and not x_sym:
                # the coarse optima did not survive refinement: solve at full resolution from the starts
                ref = solve_multiple(m0, G0, cinv, n, integrator, s_j, tol=tol, max_iter=max_iter, **solve_kw)
                keep = np.arange(len(names))
                skipped = keep[:0]
                m_f, G_f, nrm_f, cost_f, conv_f = ref.m, ref.joints, ref.residual_norm, ref.cost, ref.converged
                it_f = iters + ref.iterations
                okf = np.flatnonzero(conv_f)
            if okf.size:
                if found is None or np.min(cost_f[okf]) < found['cost_f'][found['okf']].min():
                    found = dict(zip(_FOUND, (m_f, G_f, nrm_f, cost_f, conv_f, keep, names, skipped, res, s_j, n, K,
                                          steps, it_f, okf, n_coarse, n_coarse_optima, ok)))
                continue
            refined_fail = (steps, float(np.nanmin(nrm_f)))
            budget.best_residual = min(budget.best_residual, refined_fail[1])
            if not x_sym and stage != 'basic-more':
                break
    except SolveInterrupted:
        if found is None:        # the deadline during the finer check keeps the plan in hand
            raise
    if found is not None:             # the cheapest stage's results
        (m_f, G_f, nrm_f, cost_f, conv_f, keep, names, skipped, res, s_j, n, K, steps, it_f, okf, n_coarse,
         n_coarse_optima, ok) = (found[k] for k in _FOUND)
    if ok.size == 0:
        return no_plan(f'no start converged for {goal_text(gd)}: best residual {best_nrm:.3e} > tol {tol:.1e}')
    if okf.size == 0:
        return no_plan(
            f'no start converged for goal xyz={np.round(gd[:3, 3], 6).tolist()} after refinement '
            f'to {refined_fail[0]} steps: best residual {refined_fail[1]:.3e} > tol {tol:.1e}')
    distinct = _distinct(m_f[okf], cost_f[okf])
    i = int(okf[np.argmin(cost_f[okf])])
    candidates = [{'start': names[int(keep[j])], 'cost': float(cost_f[j]), 'converged': bool(conv_f[j])}
                  for j in range(len(keep))]
    candidates += [{'start': names[int(j)], 'cost': float(res.cost[j]), 'converged': True, 'refined': False}
                   for j in skipped]
    extremal = assemble(g0, m_f[i], G_f[i], cinv, s_j, n, integrator)
    g_end = extremal.g[-1]
    endpoint = float(np.linalg.norm(se3.log(se3.inverse(gd) @ g_end)))
    diag = extremal.diagnostics()
    return Plan(converged=True, cost=float(cost_f[i]), residual_norm=float(nrm_f[i]), endpoint_error=endpoint,
                euler_error=euler_error(g_end, gd), costate0=m_f[i].copy(), iterations=int(it_f[i]),
                local_optima_seen=max(len(distinct), n_coarse_optima if n_coarse != n else 0),
                solve_time_s=time.perf_counter() - t_start, extremal=extremal,
                trajectory=None, g0=g0, gd=gd, weights=c, actuation=actuation, integrator=integrator,
                steps=steps, segments=K, start=names[int(keep[i])], energy_drift=diag['energy_drift'],
                casimir_drift=diag['casimir_drift'], momentum_drift=diag['momentum_drift'],
                candidates=candidates)


# goals within this distance (symmetry.symmetric_part's eps) of one symmetric about body x are solved
# from the symmetric goal's extremals (orbit_seeds); beyond it the general starts do well (measured:
# pitch 5 deg off converges from either in 5-10 iterations)
_NEAR_SYMMETRIC = 0.02
# |roll| below which a goal along x is a straight run, not an orbit (the general starts solve it)
_MIN_ROLL = 1e-3
_SYM_STEPS_PER_SEGMENT = 8       # 'split4': its error constant is ~10x RKMK4's
# another mesh's family replaces the one in hand only when its coarse cost is below by this fraction (the
# same family on two meshes differs by the discretisation, ~1e-5; the families found there by 0.3-3 %)
_OTHER_MESH_GAIN = 1e-4


def _solve_about_x(g0, gd, D, c, cinv, actuation, integrator, steps, seg_wanted, mesh, auto_mesh, tol, max_iter, cfg,
                   budget):
    """Goals symmetric or nearly symmetric about body x (:mod:`symmetric`): ``None`` when ``D`` is not
    one, or when no extremal converged (the general path then runs).  ``integrator``, ``steps``: the
    caller's (``None``: ours).  An exactly symmetric goal needs ``'split4'`` (with RKMK4 or the paper's
    scheme it has no discrete solution: the general path says so); a nearly symmetric one is solved
    with the caller's integrator from the ``'split4'`` extremals of the symmetric goal."""
    D0, delta, eps = symmetric_part(D)
    phi = abs(float(se3.so3_log(D0[:3, :3])[0]))
    exact = eps <= 1e-10
    if eps > _NEAR_SYMMETRIC or phi < _MIN_ROLL:
        return None
    L = abs(float(D0[0, 3]))
    tol = tol * max(1.0, L / 100.0)
    lam = stiffness(D0, c, actuation)
    # a segment per unit of the saddle rate (twice the general path's): the loops and rolls along long
    # runs need them (60 m + 45 deg roll: 4082 on 48 segments, 3786.03 on 60 and 64, 3942.6 on 32)
    K = max(seg_wanted, int(min(MAX_SEGMENTS // 2, math.ceil(lam))))
    if steps is not None:
        K = choose_segments(steps, K)
    # the symmetric families turn in the middle of the run (roll during it, two half-turns) or in
    # loops: the uniform mesh resolves them better than the graded one (measured, 20 m + 179 deg roll:
    # cost error 8e-7 against 1.2e-5 at 256 steps; 40 m + 90 deg: the graded mesh ends 0.5 % higher)
    graded = (mesh == 'graded') if not auto_mesh else lam > 2 * K
    n = max(_SYM_STEPS_PER_SEGMENT, -(-int(cfg['steps']) // K)) if steps is None else steps // K
    # the symmetric goal's extremals with 'split4' (at >= 8 steps a segment: its error constant is ~10x
    # RKMK4's), the actual goal's with the integrator asked for (ours: 'split4', c_q = c_r)
    n_sym = n if integrator in (None, 'split4') else max(n, _SYM_STEPS_PER_SEGMENT)
    integ = 'split4' if integrator is None else integrator
    kw = {'deadline': budget.deadline, 'cancel': budget.cancel}
    sols = solve_symmetric(D0, c, cinv, K, n_sym, graded, tol, **kw)
    if steps is None:
        # which family the starts reach depends on the mesh (issue 18: 10 m + 45 deg roll, 137.33 on the
        # uniform 32 segments, 133.22 on graded ones; 40 m + 90 deg 1879.29 on 40 uniform, 1834.28 on 64
        # graded; 60 m + 45 deg 3859.18 on 60, 3846.17 on 64 graded), so when the step count is ours a
        # second coarse pass runs, on the other grading (the goal's own segmentation, when the mesh is ours)
        # or, for the long runs given more segments, on twice the general segments, graded; only a clearly
        # cheaper family is refined there (one extra pass: a second doubled the median time, for no goal)
        if K > seg_wanted or not auto_mesh:
            meshes = [(min(MAX_SEGMENTS, 2 * seg_wanted if 2 * seg_wanted > K else 2 * K), graded or auto_mesh)]
        else:
            meshes = [(K, not graded)]
        for Km, gm in meshes:
            nm = max(_SYM_STEPS_PER_SEGMENT, -(-int(cfg['steps']) // Km))
            try:
                more = solve_symmetric(D0, c, cinv, Km, nm, gm, tol, below=sols[0].cost * (1.0 - _OTHER_MESH_GAIN)
                                       if sols else None, **kw)
            except SolveInterrupted:
                if not sols:
                    raise
                break                  # the deadline: the extremals in hand
            if more and (not sols or more[0].cost < sols[0].cost):
                sols = more
    if not sols:
        return None
    n = sols[0].n if steps is None else n
    candidates = [{'start': x.name, 'cost': x.cost, 'converged': True} for x in sols]
    if exact and integ == 'split4':
        return plan_from(g0, gd, c, cinv, actuation, sols[0], budget.t_start, candidates, len(sols))
    if exact:
        # RKMK4 or the paper's scheme asked for: their roll-costate drift leaves the discrete system
        # of a symmetric goal without an exact solution unless it is below the tolerance; Newton from
        # the 'split4' extremals, and if that does not converge the general path (which says why)
        ms_ = np.array([x.m for x in sols])
        res = solve_multiple(ms_, np.array([x.joints for x in sols]), cinv, n, integ, sols[0].s_j, tol=tol,
                             max_iter=max_iter, patience=None, stall=10, **kw)
        ok = np.flatnonzero(res.converged)
        if ok.size == 0:
            return None             # the general path (it may find a family whose drift is below tol)
        i = int(ok[np.argmin(res.cost[ok])])
        sol = Solution(sols[i].name, res.m[i], res.joints[i], float(res.cost[i]), float(res.residual_norm[i]), True,
                       sols[i].s_j, n, integ, int(res.iterations[i]) + sols[i].iterations)
        return plan_from(g0, gd, c, cinv, actuation, sol, budget.t_start, candidates, len(sols))
    # nearly symmetric: the symmetric extremals rotated about x to the stationary points of the
    # first-order cost change, then Newton on the actual goal
    names, ms, Gs = [], [], []
    for x in sols[:2]:
        nm, m, G = orbit_seeds(x, D0, D)
        names += nm
        ms.append(m)
        Gs.append(G)
    s_j = sols[0].s_j
    res = solve_multiple(np.concatenate(ms), np.concatenate(Gs), cinv, n, integ, s_j, tol=tol, max_iter=max_iter,
                         patience=None, stall=10, **kw)
    if not res.converged.any():
        # extremals with an internal turn (soft directions) stall: Newton on the valley, from the seed
        # with the lower predicted cost that is closest to converging
        for i in sorted(range(len(names)), key=lambda i: (i % 2, res.residual_norm[i]))[:2]:
            if res.residual_norm[i] > 1e-3:
                continue
            v = refine_valley(res.m[i], res.joints[i], cinv, n, integ, s_j, tol=tol, max_iter=30, **kw)
            res.m[i], res.joints[i], res.cost[i] = v.m[0], v.joints[0], v.cost[0]
            res.residual_norm[i], res.converged[i] = v.residual_norm[0], v.converged[0]
            res.iterations[i] += v.iterations[0]
            if v.converged[0]:
                break
    out = [Solution(names[i], res.m[i], res.joints[i], float(res.cost[i]), float(res.residual_norm[i]), True, s_j, n,
                    integ, int(res.iterations[i])) for i in np.flatnonzero(res.converged)]
    candidates = [{'start': names[i], 'cost': float(res.cost[i]), 'converged': bool(res.converged[i])}
                  for i in range(len(names))]
    # and the general starts (another family may be cheaper once the symmetry is broken), one attempt
    try:
        gen = solve_kinematic(g0, gd, c, cinv, actuation, integ, steps, steps is None, seg_wanted, mesh, tol, max_iter,
                              cfg, budget, x_sym_mode=False, max_attempts=1, stall=10)
        out.append(Solution(gen.start, gen.costate0, None, gen.cost, gen.residual_norm, True, None, 0, integ,
                            gen.iterations))
        candidates += gen.candidates
    except SolveInterrupted:
        if not out:
            raise
        gen = None
    except PlanningError:
        gen = None
    if not out:
        return None
    best = min(out, key=lambda x: x.cost)
    if best.joints is None:
        gen.candidates = candidates
        gen.local_optima_seen = len(out)
        gen.solve_time_s = time.perf_counter() - budget.t_start
        return gen
    return plan_from(g0, gd, c, cinv, actuation, best, budget.t_start, candidates, len(out))
