"""Extending the energy in UFL: an axial elastic foundation added by the user.

A straight bar on a foundation of stiffness k (force per length per length) along x, pulled
by F at its tip. The beam stays straight and unrotated, where the Simo-Reissner strain
v3 - 1 = u' is exact, so EA u'' = k u with u(0) = 0, EA u'(L) = F:
u(L) = F tanh(beta L) / (EA beta), beta = sqrt(k / EA).
"""

import math

import numpy as np
import pytest
import ufl
from cases import cantilever, isotropic

from fenicsbeam.solver import solve


@pytest.mark.mpi
def test_axial_foundation_added_in_ufl():
    EA, k, F = 10.0, 40.0, 1.0

    def foundation(problem):
        for g in problem.groups:  # every group of beams
            problem.add_energy(0.5 * k * g.u[0] ** 2 * problem.jac * g.dx)

    scene = cantilever(
        elements=16, degree=3, section=isotropic(EA=EA), force=(F, 0.0, 0.0), steps=1
    )
    problem, report = solve(scene, extend=foundation)
    assert report.converged
    tip, _ = problem.end_state("beam", "end")
    beta = math.sqrt(k / EA)
    exact = F * math.tanh(beta) / (EA * beta)
    assert abs(tip[0] - 1.0 - exact) < 1e-9
    assert np.allclose(tip[1:], 0.0, atol=1e-14)
    # without the foundation the bar would stretch by F L / EA = 0.1
    assert abs(exact - 0.1) > 0.05


@pytest.mark.mpi
def test_strain_energy_and_internal_moment_are_reachable():
    """Roll-up under M = pi EI / L: w = M^2 / (2 EI) uniformly, m = (0, 0, M) everywhere."""
    from mpi4py import MPI

    import dolfinx.fem

    M = math.pi
    scene = cantilever(elements=16, degree=3, section=isotropic(), moment=(0.0, 0.0, M), steps=2)
    problem, report = solve(scene)
    assert report.converged
    (g,) = problem.groups
    energy = dolfinx.fem.form(g.strain_energy_density * problem.jac * g.dx)
    total = MPI.COMM_WORLD.allreduce(dolfinx.fem.assemble_scalar(energy), op=MPI.SUM)
    assert abs(total - M**2 / 2) < 1e-9  # discretisation error O(h^6)
    moment_error = dolfinx.fem.form(
        ufl.dot(g.m - ufl.as_vector([0, 0, M]), g.m - ufl.as_vector([0, 0, M])) * g.dx
    )
    assert MPI.COMM_WORLD.allreduce(dolfinx.fem.assemble_scalar(moment_error), op=MPI.SUM) < 1e-12
