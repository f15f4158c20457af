"""The kinetic-energy weights of paper (10)-(11): the largest diagonal C with C <= M (max det C).

Reference: for a 2x2 block ``[[a, b], [b, d]]`` the max-det diagonal below it is closed form,
``c = (1 - |b| / sqrt(a d)) (a, d)`` (Lagrange: ``c1 d = c2 a`` and ``(a - c1)(d - c2) = b^2``).
"""

import json

import numpy as np
import pytest

from auv_msgs_py import se3
from auv_planner import cli
from auv_planner.extremals import energy_weights
from auv_planner.planner import PlanInputError, default_model, plan

M = default_model().M
IDX = {'full': np.arange(6), 'underactuated': np.array([0, 4, 5])}


@pytest.mark.parametrize('actuation', ['full', 'underactuated'])
def test_energy_weights_are_below_M_and_each_is_maximal(actuation):
    c = energy_weights(M, actuation)
    idx = IDX[actuation]
    Ms, C = M[np.ix_(idx, idx)], np.diag(c[idx])
    scale = np.max(np.abs(Ms))
    assert np.linalg.eigvalsh(Ms - C)[0] >= -1e-12 * scale          # C <= M on the admissible twists
    for k in range(len(idx)):                                         # no c_i can grow alone
        grown = C.copy()
        grown[k, k] *= 1.0 + 1e-9
        assert np.linalg.eigvalsh(Ms - grown)[0] < 0.0, (actuation, idx[k])
    # REMUS: r is uncoupled inside {u, q, r}, so its weight is its own mass-matrix entry
    if actuation == 'underactuated':
        assert c[5] == pytest.approx(M[5, 5], rel=1e-10)


def test_energy_weights_maximise_det_and_match_the_2x2_closed_form():
    a, b, d = 31.41, 0.5974, 8.33              # REMUS (u, q) block: m, m z_G, Iyy - Mqdot
    M2 = np.eye(6) * 100.0
    M2[0, 0], M2[4, 4], M2[0, 4], M2[4, 0] = a, d, b, b
    c = energy_weights(M2, 'full')
    k = 1.0 - b / np.sqrt(a * d)
    assert c[0] == pytest.approx(k * a, rel=1e-9) and c[4] == pytest.approx(k * d, rel=1e-9)
    # any other feasible diagonal on the boundary has a smaller determinant
    for c1 in np.linspace(0.5 * a, 0.999 * a, 7):
        c4 = d - b * b / (a - c1)
        if c4 > 0:
            assert c1 * c4 <= c[0] * c[4] * (1 + 1e-9)


def test_energy_weights_do_not_depend_on_units():
    """Scaling an axis (a change of unit) scales its weight by the square and leaves the others."""
    Dm = np.diag([2.0, 1.0, 1.0, 10.0, 0.5, 3.0])
    c = energy_weights(M, 'full')
    cs = energy_weights(Dm @ M @ Dm, 'full')
    assert np.allclose(cs, c * np.diag(Dm) ** 2, rtol=1e-8)


def test_bad_mass_matrix_is_refused():
    from auv_planner.extremals import ExtremalInputError
    with pytest.raises(ExtremalInputError, match='M:'):
        energy_weights(-np.eye(6))
    with pytest.raises(ExtremalInputError, match='M:'):
        energy_weights(np.ones((3, 3)))


def test_plan_accepts_weights_energy():
    gd = se3.make_pose(se3.rpy_to_rotmat(np.radians([0, 10, 150])), np.array([5.0, 15.0, 2.0]))
    p = plan(None, gd, weights='energy', time_law=None)
    assert p.weights_mode == 'energy' and np.allclose(p.weights, energy_weights(M, 'underactuated'))
    ref = plan(None, gd, weights=tuple(energy_weights(M, 'underactuated')), time_law=None)
    assert p.cost == pytest.approx(ref.cost, rel=1e-12)
    assert p.to_dict()['weights_mode'] == 'energy'
    with pytest.raises(PlanInputError, match='weights'):
        plan(None, gd, weights='kinetic')


def test_auv_plan_weights_energy_prints_and_reports_them(capsys):
    assert cli.main(['--goal-xyz', '20', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--weights', 'energy']) == 0
    out = capsys.readouterr().out
    assert 'weights energy' in out and f'{energy_weights(M, "underactuated")[0]:.6f}'[:6] in out
    assert cli.main(['--goal-xyz', '20', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--weights', 'energy',
                     '--json', '--actuation', 'full']) == 0
    d = json.loads(capsys.readouterr().out)
    assert d['weights_mode'] == 'energy' and np.allclose(d['weights'], energy_weights(M, 'full'))


@pytest.mark.parametrize('args', [['--weights', 'kinetic'], ['--weights', '1', '2'], ['--weights'] + ['x'] * 6])
def test_auv_plan_bad_weights_are_one_line(args, capsys):
    assert cli.main(['--goal-xyz', '1', '0', '0', '--goal-rpy-deg', '0', '0', '0'] + args) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and '--weights' in err


def _pose(xyz, rpy_deg):
    return se3.make_pose(se3.rpy_to_rotmat(np.radians(rpy_deg)), np.asarray(xyz, dtype=float))


# benchmarks/plan_sweep.py's weights_76 (seed 2027), rounded: stiff, anisotropic turning weights whose
# first segmentation (32) does not converge, so the planner falls back to 64 segments
W76 = dict(g0=_pose([1.2661, 9.0449, 3.2776], [20.9851, 6.1212, -139.0434]),
           gd=_pose([9.3771, 14.1416, 2.5024], [-36.6705, 51.4717, 12.6908]),
           weights=(3.8848, 3.1166, 2.0276, 0.7313, 4.6998, 0.7857))


def test_fallback_segmentations_use_their_own_damping_and_reach_the_same_extremal(monkeypatch):
    """The fallback stages run Levenberg-Marquardt with ``_FALLBACK_DAMPING`` (the first stage with the
    default): on this goal in fewer iterations than with the default damping, to the same optimum."""
    from auv_planner import kinematic_plan as P
    seen = []
    real = P.solve_multiple

    def recording(m0, G0, *a, **kw):
        r = real(m0, G0, *a, **kw)
        seen.append((G0.shape[1] - 1, kw.get('damping'), int(r.iterations.sum())))
        return r

    monkeypatch.setattr(P, 'solve_multiple', recording)
    with np.errstate(all='ignore'):
        p = plan(**W76, time_law=None)
    fast = list(seen)
    assert p.segments == 64 and [(k, d) for k, d, _ in fast] == [(32, None), (64, P._FALLBACK_DAMPING)], fast
    seen.clear()
    monkeypatch.setattr(P, '_FALLBACK_DAMPING', None)           # the default damping everywhere
    with np.errstate(all='ignore'):
        q = plan(**W76, time_law=None)
    assert q.segments == 64
    assert abs(p.cost - q.cost) <= 1e-9 * q.cost, (p.cost, q.cost)
    its = lambda calls: sum(i for k, d, i in calls if k == 64)  # noqa: E731
    assert its(fast) < 0.5 * its(seen), (fast, seen)      # measured: 149 against 627 start-iterations


# benchmarks/plan_sweep.py's weights_86 (seed 2027, exact): on its fallback segmentation (70) none of
# the basic starts converges, and the long-roll variants reach the optimum
W86 = dict(g0=_pose([-9.751053071343929, 0.30541411441717514, 4.591352824367725],
                    [17.746883781336194, 3.7872931591647543, -42.901171398927886]),
           gd=_pose([18.578357325819013, -23.991090755002297, -28.00062216958919],
                    [4.122532762326273, 8.0479199889227, 130.63153233215417]),
           weights=(1.0610406871757452, 0.217121488831432, 1.5678849939489936, 1.126318868506882,
                    5.796353759836457, 0.5369497615160059))


def test_fallback_tries_the_basic_starts_first_and_the_variants_when_they_fail(monkeypatch):
    """On a finer segmentation the basic starts run alone first, the other variants only when none of
    them converges (W76: they converge, 3 starts; W86: they fail, then the 14 others), with the plan
    of main's code before this change (W86: 2924.6275108 from 'forward-long-roll' on 70 segments,
    `plan_sweep.py --weights 120`)."""
    from auv_planner import kinematic_plan as P
    seen = []
    real = P.solve_multiple

    def recording(m0, G0, *a, **kw):
        r = real(m0, G0, *a, **kw)
        seen.append((G0.shape[1] - 1, len(m0), int(r.converged.sum())))
        return r

    monkeypatch.setattr(P, 'solve_multiple', recording)
    with np.errstate(all='ignore'):
        p = plan(**W76, time_law=None)
    assert p.segments == 64 and [(k, s) for k, s, _ in seen] == [(32, 3), (64, 3)], seen
    seen.clear()
    with np.errstate(all='ignore'):
        p = plan(**W86, time_law=None)
    assert seen[:2] == [(35, 3, 0), (70, 3, 0)] and seen[2][:2] == (70, 14) and seen[2][2] >= 1, seen
    assert p.start == 'forward-long-roll' and p.segments == 70
    assert abs(p.cost - 2924.6275108) <= 1e-9 * 2924.6, p.cost
