"""The active-set step (a few binding constraints, solved exactly) against PIQP: on the
solver's own QPs along fuzzed target streams and on random QPs, every answer meets the
constraints, satisfies the KKT conditions and costs no more than PIQP's."""

from __future__ import annotations

import numpy as np
import piqp
import pytest
from scipy.linalg.lapack import dposv
from scipy.optimize import nnls

from handteach.mapping.retarget import RetargetConfig, Retargeter
from handteach.mapping.retarget.active_set import REGULARISED_FEASIBLE_TOL, ActiveSetStep
from handteach.robot.kinematics import RobotModel
from handteach.robot.profile import load_profile
from handteach.robot.scene import load_scene

DT_S = 1.0 / 30.0


def _objective(H: np.ndarray, c: np.ndarray, x: np.ndarray) -> float:
    return float(0.5 * x @ H @ x + c @ x)


def _piqp(H, c, lower, upper, G, h, eps: float = 1e-10) -> np.ndarray:
    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    solver.settings.eps_abs = solver.settings.eps_rel = eps
    if G is None:
        solver.setup(H, c, x_l=lower, x_u=upper)
    else:
        solver.setup(H, c, G=G, h_u=h, x_l=lower, x_u=upper)
    assert solver.solve() == piqp.PIQP_SOLVED
    return np.array(solver.result.x)


def _assert_kkt(H, c, lower, upper, G, h, x, feasible_tol: float = 1e-12) -> None:
    """x feasible, and -(H x + c) a non-negative combination of the constraints that bind."""
    assert np.all(x >= lower - feasible_tol) and np.all(x <= upper + feasible_tol)
    rows = [np.eye(len(x)), -np.eye(len(x))]
    slack = [upper - x, x - lower]
    if G is not None:
        assert np.all(G @ x <= h + feasible_tol)
        rows.append(G)
        slack.append(h - G @ x)
    A, s = np.vstack(rows), np.concatenate(slack)
    binding = s < 1e-9
    gradient = H @ x + c
    if not binding.any():
        np.testing.assert_allclose(gradient, 0.0, atol=1e-9)
        return
    # non-negative least squares: with dependent rows the multipliers are not unique, and
    # the least-norm ones may be negative where a non-negative set exists
    lam, _ = nnls(A[binding].T, -gradient)
    np.testing.assert_allclose(A[binding].T @ lam, -gradient, atol=1e-7 * max(1.0, float(np.abs(gradient).max())))


@pytest.mark.parametrize(("robot", "collision"), [("px100", True), ("panda", True), ("panda", False)])
def test_active_set_solves_the_steps_the_exact_step_declines(robot: str, collision: bool) -> None:
    profile = load_profile(robot)
    model = RobotModel(profile)
    retargeter = Retargeter(model, load_scene("seed_b") if collision else None,
                            RetargetConfig(collision=collision, dt_s=DT_S))
    retargeter.reset(profile.home_rad)
    solver = retargeter.solver
    rng = np.random.default_rng(23 if robot == "px100" else 19)
    T_home = model.frame_pose(profile.home_rad)
    T = T_home.copy()
    declined = solved = 0
    for step in range(300):
        if step % 20 == 0:     # a new random target now and then: moves that hit the limits
            T = T_home.copy()
            T[:3, 3] += rng.uniform(-0.25, 0.25, 3) * (0.5 if robot == "px100" else 1.0)
        retargeter.set_target(T)
        _, G, h = solver.build(DT_S)
        if solver._unconstrained_step(G, h) is None:
            declined += 1
            x = solver._constrained_step(G, h)
            if x is not None:
                solved += 1
                H, c = solver.H, solver.c
                _assert_kkt(H, c, solver.lower, solver.upper, G, h, x,
                            REGULARISED_FEASIBLE_TOL if solver._active_set.regularised else 1e-12)
                reference = _piqp(H, c, solver.lower, solver.upper, G, h)
                # the same minimiser: PIQP's point costs no less, and lies within its tolerance
                # in H's norm (along the posture's flat directions x may differ by 1e-4 rad)
                gap = _objective(H, c, reference) - _objective(H, c, x)
                assert gap >= -1e-12
                d = reference - x
                assert 0.5 * d @ H @ d <= gap + 1e-12
                assert gap < 1e-8
        retargeter.step(DT_S)
    assert declined > 20
    assert solved >= 0.99 * declined     # the box alone and crowded rows too: PIQP is left almost nothing


def test_active_set_on_random_qps() -> None:
    rng = np.random.default_rng(5)
    solved = 0
    for _trial in range(300):
        n = int(rng.integers(2, 8))
        M = rng.normal(size=(n, n))
        H = np.asfortranarray(M @ M.T + rng.uniform(1e-3, 1.0) * np.eye(n))
        c = rng.normal(size=n)
        half = rng.uniform(0.05, 2.0, n)
        centre = rng.normal(size=n) * 0.5
        lower, upper = centre - half, centre + half
        m = int(rng.integers(0, 5))
        G = rng.normal(size=(m, n)) if m else None
        # rows through a point inside the box: the QP is feasible
        h = G @ centre + rng.uniform(0.01, 1.0, m) if G is not None else None
        factor, H_inv_c, info = dposv(H, c)
        assert info == 0
        x = ActiveSetStep(n, m).solve(factor, -H_inv_c, lower, upper, G, h)
        if x is None:
            continue
        solved += 1
        _assert_kkt(H, c, lower, upper, G, h, x)
        reference = _piqp(H, c, lower, upper, G, h)
        assert _objective(H, c, x) <= _objective(H, c, reference) + 1e-9
    assert solved > 280


def _dependent_rows(rng: np.random.Generator, n: int, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clearance-like rows that depend on each other: copies, scaled copies, combinations of
    other rows and rows along one joint (parallel to a box side), all through a point near
    ``centre`` so that several bind at once and the QP stays feasible."""
    base = rng.normal(size=(int(rng.integers(1, n + 1)), n))
    rows = [base]
    for _ in range(int(rng.integers(1, 2 * n + 2))):
        kind = int(rng.integers(0, 4))
        if kind == 0:
            rows.append(base[[int(rng.integers(0, len(base)))]])
        elif kind == 1:
            rows.append(rng.uniform(0.1, 10.0) * base[[int(rng.integers(0, len(base)))]])
        elif kind == 2:
            rows.append((rng.uniform(0.0, 1.0, len(base)) @ base)[None, :])
        else:
            e = np.zeros((1, n))
            e[0, int(rng.integers(0, n))] = rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 2.0)
            rows.append(e)
    G = np.vstack(rows)
    # exactly through the centre (so rows that are copies bind together) or a little past it
    h = G @ centre + np.where(rng.random(len(G)) < 0.7, 0.0, rng.uniform(0.0, 0.05, len(G)))
    return G, h


def test_active_set_on_random_qps_with_dependent_rows_and_active_bounds() -> None:
    """Dependent rows (copies, multiples, combinations, rows along a joint) with the optimum
    pushed out of the box, cold and from a random start set: the active set settles nine in
    ten or more, every answer meets the KKT conditions, costs no more than PIQP's and is
    PIQP's minimiser."""
    rng = np.random.default_rng(11)
    solved = regularised = bounds_binding = trials = warm_started = 0
    for _trial in range(300):
        n = int(rng.integers(2, 8))
        M = rng.normal(size=(n, n))
        H = np.asfortranarray(M @ M.T + rng.uniform(1e-3, 1.0) * np.eye(n))
        half = rng.uniform(0.05, 1.0, n)
        centre = rng.normal(size=n) * 0.3
        lower, upper = centre - half, centre + half
        G, h = _dependent_rows(rng, n, centre)
        # the unconstrained minimiser far away: rows and box sides bind at once
        c = -H @ (centre + rng.normal(size=n) * rng.uniform(1.0, 5.0))
        factor, H_inv_c, info = dposv(H, c)
        assert info == 0
        trials += 1
        step = ActiveSetStep(n, len(G))
        x = step.solve(factor, -H_inv_c, lower, upper, G, h)
        if x is None:
            continue
        solved += 1
        regularised += step.regularised
        _assert_kkt(H, c, lower, upper, G, h, x, REGULARISED_FEASIBLE_TOL)
        bounds_binding += bool(np.any(np.minimum(upper - x, x - lower) < 1e-9))
        reference = _piqp(H, c, lower, upper, G, h)
        gap = _objective(H, c, reference) - _objective(H, c, x)
        assert gap >= -1e-8 * max(1.0, abs(_objective(H, c, reference)))
        d = reference - x
        assert 0.5 * d @ H @ d <= max(gap, 0.0) + 1e-7
        # started from a random set (a last step's, partly stale): the same minimiser
        start = rng.choice(2 * n + len(G), size=int(rng.integers(1, n + 1)), replace=False).astype(np.intp)
        warm = step.solve(factor, -H_inv_c, lower, upper, G, h, start)
        if warm is not None:
            warm_started += 1
            _assert_kkt(H, c, lower, upper, G, h, warm, REGULARISED_FEASIBLE_TOL)
            d = warm - x
            assert 0.5 * d @ H @ d <= 1e-7 * max(1.0, abs(_objective(H, c, x)))
    assert warm_started >= 0.8 * solved
    # crowded random rows now and then make the simple active set cycle (PIQP then solves them);
    # the solver's own steps settle all but a few (the test above)
    assert solved >= 0.9 * trials
    assert regularised > 20           # the dependent case was met, not only independent rows
    assert bounds_binding > 50


def test_active_set_settles_dependent_rows_and_declines_nan() -> None:
    """The same row twice, both broken: the minimiser on x0 = 1 (no longer PIQP's turn); NaN: declined."""
    H = np.asfortranarray(np.eye(2))
    c = np.array([-2.0, 0.0])
    factor, H_inv_c, _ = dposv(H, c)
    G = np.array([[1.0, 0.0], [1.0, 0.0]])
    h = np.array([1.0, 1.0])
    step = ActiveSetStep(2, 2)
    x = step.solve(factor, -H_inv_c, np.full(2, -5.0), np.full(2, 5.0), G, h)
    assert x is not None
    np.testing.assert_allclose(x, [1.0, 0.0], atol=REGULARISED_FEASIBLE_TOL)
    assert np.all(G @ x <= h + REGULARISED_FEASIBLE_TOL)
    assert step.solve(factor, np.array([np.nan, 0.0]), np.full(2, -5.0), np.full(2, 5.0), None, None) is None
