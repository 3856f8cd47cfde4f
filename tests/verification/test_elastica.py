"""Euler's elastica: a cantilever under a tip force perpendicular to its axis.

Against the elliptic-integral closed form (Bisshopp & Drucker 1945) and Mattiasson's table
(1981); EA and GA are large (1e7 EI/L^2) so that the beam is nearly inextensible and
unshearable, which shifts the tip by O(P/EA) ~ 1e-6.
"""

import numpy as np
import pytest
from cases import cantilever, isotropic
from references import MATTIASSON, elastica_tip

from fenicsbeam.solver import solve

STIFF = isotropic(EI=1.0, EA=1e7)


def elastica(alpha: float, *, elements: int, degree: int, section=STIFF, steps: int = 10):
    scene = cantilever(
        elements=elements, degree=degree, section=section, force=(0.0, alpha, 0.0), steps=steps
    )
    problem, report = solve(scene)
    assert report.converged, report.message
    tip, _ = problem.end_state("beam", "end")
    return np.array([1.0 - tip[0], tip[1]])


@pytest.mark.mpi
@pytest.mark.parametrize("alpha", sorted(MATTIASSON))
def test_elastica_against_closed_form_and_mattiasson(alpha):
    tip = elastica(alpha, elements=16, degree=3)
    exact = np.array(elastica_tip(alpha))
    assert np.allclose(tip, exact, atol=5e-6)  # extensibility O(alpha / EA) + O(h^6)
    assert np.allclose(tip, MATTIASSON[alpha], atol=1e-5)  # the table's 5 digits


def test_closed_form_reproduces_mattiasson():
    for alpha, table in MATTIASSON.items():
        assert np.allclose(elastica_tip(alpha), table, atol=6e-6)


@pytest.mark.parametrize(("degree", "rate"), [(1, 2.0), (2, 4.0), (3, 6.0)])
def test_convergence_rate(degree, rate):
    """Fitted rate of the tip error on PL^2/EI = 2 (curvature varies along the beam).

    The reference is the same discrete model on a fine P3 mesh (so extensibility cancels).
    """
    section = isotropic(EI=1.0, EA=1e3)
    reference = elastica(2.0, elements=64, degree=3, section=section)
    counts = {1: (8, 16, 32, 64), 2: (4, 8, 16, 32), 3: (2, 4, 8)}[degree]
    errors = [
        np.linalg.norm(elastica(2.0, elements=n, degree=degree, section=section) - reference)
        for n in counts
    ]
    fitted = -np.polyfit(np.log(counts), np.log(errors), 1)[0]
    assert fitted > rate - 0.25, (errors, fitted)


@pytest.mark.parametrize("slenderness", [1e3, 1e4, 1e5])
def test_slender_beam_does_not_lock(slenderness):
    """Rectangular section of depth h = L / slenderness: EA / EI = 12 (L / h)^2, up to 1.2e9.

    With reduced quadrature the error against the elastica stays at the level of a moderate
    slenderness (full integration would lock: the tip would hardly move).
    """
    ratio = 12 * slenderness**2
    section = isotropic(EI=1.0, EA=ratio, GA=ratio * 5 / 12)
    tip = elastica(2.0, elements=16, degree=2, section=section)
    assert np.allclose(tip, elastica_tip(2.0), atol=3e-6)
