"""The solver's Newton stopping test (fenicsbeam.solver._convergence_test) on given histories."""

from petsc4py import PETSc

from fenicsbeam.solver import _convergence_test

REASON = PETSc.SNES.ConvergedReason


def _run(history, *, atol=1e-30, floor=1e-10, stol=1e-14, max_iterations=25, scale=None):
    """Feed (step, |F|) pairs (|x| = 1) to a fresh test; the iteration and reason it stops at."""
    test = _convergence_test(atol, floor, stol, max_iterations, scale=scale)
    for it, (step, fnorm) in enumerate(history):
        reason = test(None, it, (1.0, step, fnorm))
        if reason != REASON.CONVERGED_ITERATING:
            return it, reason
    return None, REASON.CONVERGED_ITERATING


def test_stops_at_the_first_step_that_no_longer_halves_a_residual_at_the_floor():
    # 1e-7 is 1000 floors; the steps are below 1e-6 of |x| from iteration 3 on
    history = [(0.0, 1.0), (1e-1, 1e-3), (1e-3, 5e-8), (1e-7, 2e-8), (5e-8, 1.5e-8), (5e-8, 1.4e-8)]
    assert _run(history) == (4, REASON.CONVERGED_SNORM_RELATIVE)


def test_goes_on_while_newton_still_halves_it():
    history = [(0.0, 1.0), (1e-1, 1e-3), (1e-7, 8e-8), (1e-7, 3e-8), (1e-8, 1e-8), (1e-8, 9e-9)]
    assert _run(history) == (5, REASON.CONVERGED_SNORM_RELATIVE)


def test_never_stops_above_the_floor_or_with_large_steps():
    above = [(0.0, 1.0)] + [(1e-8, 1e-3)] * 30  # stagnant, far above 1000 floors
    assert _run(above, max_iterations=25) == (25, REASON.DIVERGED_MAX_IT)
    large = [(0.0, 1.0)] + [(1e-3, 1e-9)] * 30  # at the floor but steps of 1e-3 |x|
    assert _run(large, max_iterations=25) == (25, REASON.DIVERGED_MAX_IT)


def test_round_off_steps_stop_a_stagnant_residual_above_1000_floors():
    """Long P3 cantilevers' last load steps: their residuals stagnate at 1100 floors
    (planar, 2000 elements, steps of 1e-14 of x) and 1700 (3D, 5000 elements, steps of
    1.6e-12); stopped at the first step below 1e-10 of x that does not halve the residual
    (their loads' residual: 2.02), not above 1e6 floors, nor above 1e-5 of the load's
    residual, nor with larger steps, nor without the load's residual."""
    fnorms = [7.9e-3, 1.97e-2, 3.574e-7, 3.448e-7, 3.439e-7, 3.312e-7, 3.374e-7]
    steps = [0.0, 2.6e-3, 4.4e-6, 1.05e-11, 3.65e-15, 8.1e-15, 7.6e-15]
    planar = list(zip(steps, fnorms, strict=True))
    assert _run(planar, floor=2.98e-10, scale=2.02) == (3, REASON.CONVERGED_SNORM_RELATIVE)
    assert _run(planar, floor=2.98e-10) == (None, REASON.CONVERGED_ITERATING)
    fnorms = [2.0, 4.6e3, 7.8e2, 1.9e2, 2.2, 3.7e-4, 1.366e-6, 1.384e-6, 1.379e-6]
    steps = [0.0, 0.44, 0.18, 0.084, 7.2e-3, 7.3e-5, 1.9e-8, 1.6e-12, 1.6e-12]
    solid = list(zip(steps, fnorms, strict=True))
    assert _run(solid, floor=7.69e-10, scale=2.02) == (7, REASON.CONVERGED_SNORM_RELATIVE)
    larger = [(0.0, 1.0)] + [(1e-9, 1e-5)] * 30  # stagnant at 1e4 floors, steps of 1e-9
    assert _run(larger, floor=1e-9, scale=1.0) == (25, REASON.DIVERGED_MAX_IT)
    above = [(0.0, 1.0)] + [(1e-15, 2e-3)] * 30  # round-off steps, above 1e6 floors
    assert _run(above, floor=1e-9, scale=1e3) == (25, REASON.DIVERGED_MAX_IT)
    stiff = [(0.0, 1.0)] + [(1e-11, 1e-3)] * 30  # 1e4 floors, 1e-3 of the load's
    assert _run(stiff, floor=1e-7, scale=1.0) == (25, REASON.DIVERGED_MAX_IT)


def test_a_quadratic_step_to_the_floor_stops_at_once():
    history = [(0.0, 1.0), (1e-2, 1e-4), (1e-5, 1e-8), (1e-10, 5e-9)]
    assert _run(history) == (3, REASON.CONVERGED_SNORM_RELATIVE)


def test_absolute_tolerance_and_non_finite_residuals():
    assert _run([(0.0, 1.0), (1e-2, 1e-31)]) == (1, REASON.CONVERGED_FNORM_ABS)
    assert _run([(0.0, 1.0), (1e-2, float("nan"))]) == (1, REASON.DIVERGED_FUNCTION_NANORINF)


def test_a_blown_up_newton_stops_at_once():
    """A residual 100 times the least one since the first iteration: diverging, stopped."""
    # the 3D roll-up's attempt at a quarter turn per step (bench_robustness.py): 25 before
    history = [(0.0, 3.1), (1.0, 9.8e3), (1.0, 1.7e6), (1.0, 4.3e5), (1.0, 2.5e5)]
    assert _run(history) == (2, REASON.DIVERGED_DTOL)
    # the first step's jump from the start does not count
    assert _run([(0.0, 1.0), (1.0, 1e7), (1e-1, 1e5)]) == (None, REASON.CONVERGED_ITERATING)


def test_a_slow_newton_that_wanders_goes_on():
    """The elastica PL^2/EI = 30 from the straight beam (a fifth of the load): its residuals
    wander about their first value for six iterations, then converge."""
    fnorms = [6.0, 3.6e7, 4.2e6, 4.6e7, 7.6e6, 5.8e6, 3.9e6, 1.4e6, 1.9e4, 3.3e1, 2.0e-5, 1e-31]
    history = [(1.0, f) for f in fnorms]
    assert _run(history) == (11, REASON.CONVERGED_FNORM_ABS)
