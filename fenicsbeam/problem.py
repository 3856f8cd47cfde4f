r"""A scene turned into function spaces, data fields and the UFL forms of problem [P].

Unknowns on every node: the displacement :math:`u = r - r_0` (3), the quaternion :math:`q` of
the rotation from the reference frame (4) and a multiplier :math:`\mu` (1) that holds
:math:`|q| = 1` at the nodes. The frame is :math:`\Lambda = R(q)\,\Lambda_0 = R(q q_0)` and the
strains (MODEL.md eqs. 3-4, in the material frame) are

.. math:: \Gamma = \Lambda^T r' - \Lambda_0^T r_0', \qquad
          K = \mathrm{axial}(\Lambda^T\Lambda') - \mathrm{axial}(\Lambda_0^T\Lambda_0'),

so the discrete reference configuration is exactly stress free. The strain energy (eq. 5) is
:math:`w = \tfrac12 \Gamma\cdot C_N\Gamma + \tfrac12 K\cdot C_M K`, and the internal force and
moment (eq. 6) are :math:`n = \Lambda C_N \Gamma`, :math:`m = \Lambda C_M K`.

The quaternion's vector part is written in a per-beam orthonormal basis ``B`` (identity, or
with its third column along a pivot axis), so that a pivot (eq. 9) is two Dirichlet conditions
on the unknowns instead of a multiplier.
"""

from __future__ import annotations

import itertools

from mpi4py import MPI

import basix.ufl
import dolfinx
import dolfinx.fem
import numpy as np
import numpy.typing as npt
import ufl

from fenicsbeam import kinematics as kin
from fenicsbeam.centreline import quaternion_to_matrix
from fenicsbeam.geometry import (
    BeamMesh,
    ReferenceFields,
    cellwise,
    create_beam_mesh,
    lagrange_element,
)
from fenicsbeam.scene import Scene, SceneError

__all__ = ["BeamProblem"]

_counter = itertools.count()


def _orthonormal_basis(axis: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """A rotation matrix whose third column is ``axis`` (unit), shape (3, 3)."""
    a = axis / np.linalg.norm(axis)
    helper = np.eye(3)[int(np.argmin(np.abs(a)))]
    b1 = np.cross(helper, a)
    b1 /= np.linalg.norm(b1)
    return np.column_stack([b1, np.cross(a, b1), a])


def _vertex_dofs(V: dolfinx.fem.FunctionSpace, vertex: int) -> npt.NDArray[np.int32]:
    """Dofs of ``V`` at a local vertex (not collective: local look-up only)."""
    return dolfinx.fem.locate_dofs_topological(
        V, 0, np.array([vertex], dtype=np.int32), remote=False
    )


def _check_supports(scene: Scene) -> dict[int, npt.NDArray[np.float64]]:
    """Pivot axis per beam; raises on scenes the discretisation cannot represent."""
    index = {b.name: i for i, b in enumerate(scene.beams)}
    axes: dict[int, npt.NDArray[np.float64]] = {}
    supported = {index[s.beam] for s in scene.supports}
    for i, b in enumerate(scene.beams):
        if i not in supported:
            raise SceneError(
                f"{scene.source}: beam {b.name!r} has no support: it would move as a rigid body"
            )
    for s in scene.supports:
        if s.kind != "pivot":
            continue
        assert s.axis is not None
        a = np.asarray(s.axis, dtype=np.float64)
        a /= np.linalg.norm(a)
        i = index[s.beam]
        if i in axes and abs(abs(float(axes[i] @ a)) - 1.0) > 1e-12:
            raise SceneError(
                f"{scene.source}: beam {s.beam!r} has pivots with different axes at both ends"
                " (not supported)"
            )
        axes[i] = a
    return axes


class BeamProblem:
    """Spaces, fields and forms of a scene; the UFL objects are public for extension.

    Attributes:
        scene: the description solved.
        beam_mesh: parent mesh and its bookkeeping.
        reference: reference position and frame fields.
        W: mixed space of (u, q, mu) on every node.
        w: the unknown function.
        load_factor: :class:`dolfinx.fem.Constant` scaling every load, 0 to 1.
        u, q, r: displacement, spatial rotation quaternion, current position (UFL).
        Lambda: current frame [d1, d2, d3], shape (3, 3) (UFL).
        Gamma, K: material strains (UFL), shape (3,).
        n, m: spatial internal force and moment (UFL), shape (3,).
        energy: total potential energy of the conservative parts (UFL form, a number).
        virtual_work: virtual work of the non-conservative loads (UFL form, linear in the test
            function).
        dx: beam measure (reduced Gauss quadrature; integrate ``f * jac * dx`` for ds).
    """

    def __init__(self, scene: Scene, comm: MPI.Comm = MPI.COMM_WORLD):
        """Build the discretisation of ``scene`` on ``comm`` (collective)."""
        self.scene = scene
        pivot_axes = _check_supports(scene)  # before any collective call
        degree = scene.solver.degree
        self.beam_mesh: BeamMesh = create_beam_mesh(scene, comm)
        msh = self.beam_mesh.mesh
        self.reference = ReferenceFields.create(self.beam_mesh, degree)
        self._index = {b.name: i for i, b in enumerate(scene.beams)}

        element = basix.ufl.mixed_element(
            [
                lagrange_element(degree, (3,)),
                lagrange_element(degree, (4,)),
                lagrange_element(degree),
            ]
        )
        self.W = dolfinx.fem.functionspace(msh, element)
        self.w = dolfinx.fem.Function(self.W, name="unknowns")
        self._set_identity_rotation()
        self.load_factor = dolfinx.fem.Constant(msh, 0.0)

        self._define_data(pivot_axes)
        self._define_kinematics()
        self._define_forms()
        self.bcs = self._define_supports()
        self._extra_energy: list[ufl.Form] = []

    # -- set-up ---------------------------------------------------------------------------
    def _set_identity_rotation(self) -> None:
        _, dofs = self.W.sub(1).sub(0).collapse()
        self.w.x.array[dofs] = 1.0

    def _define_data(self, pivot_axes: dict[int, npt.NDArray[np.float64]]) -> None:
        """Cellwise section data and loads, and vertex-valued point loads (all Functions)."""
        msh, bm = self.beam_mesh.mesh, self.beam_mesh
        beams = self.scene.beams
        DG0v = dolfinx.fem.functionspace(msh, ("DG", 0, (3,)))
        self.C_N = dolfinx.fem.Function(DG0v, name="C_N")
        self.C_M = dolfinx.fem.Function(DG0v, name="C_M")
        self.f = dolfinx.fem.Function(DG0v, name="force_per_length")
        self.B = dolfinx.fem.Function(dolfinx.fem.functionspace(msh, ("DG", 0, (3, 3))), name="B")
        cellwise(self.C_N, np.array([b.section.force_stiffness() for b in beams])[bm.cell_beam])
        cellwise(self.C_M, np.array([b.section.moment_stiffness() for b in beams])[bm.cell_beam])
        cellwise(self.f, np.array([b.force_per_length for b in beams])[bm.cell_beam])
        bases = np.array(
            [
                _orthonormal_basis(pivot_axes[i]) if i in pivot_axes else np.eye(3)
                for i in range(len(beams))
            ]
        )
        cellwise(self.B, bases[bm.cell_beam])

        P1v = dolfinx.fem.functionspace(msh, ("Lagrange", 1, (3,)))
        self.point_force = dolfinx.fem.Function(P1v, name="point_force")
        self.dead_moment = dolfinx.fem.Function(P1v, name="dead_moment")
        self.follower_moment = dolfinx.fem.Function(P1v, name="follower_moment")
        self.pivot_stiffness = dolfinx.fem.Function(
            dolfinx.fem.functionspace(msh, ("Lagrange", 1)), name="pivot_stiffness"
        )

        def at_vertex(f: dolfinx.fem.Function, beam: str, at: str, value: npt.ArrayLike) -> None:
            v = bm.end_vertices.get((self._index[beam], at))
            if v is not None:
                dof = _vertex_dofs(f.function_space, v)
                bs = f.function_space.dofmap.bs
                f.x.array.reshape(-1, bs)[dof] += np.asarray(value)

        for load in self.scene.loads:
            at_vertex(self.point_force, load.beam, load.at, load.force)
            moment = self.dead_moment if load.moment_type == "dead" else self.follower_moment
            at_vertex(moment, load.beam, load.at, load.moment)
        for s in self.scene.supports:
            if s.kind == "pivot":
                at_vertex(self.pivot_stiffness, s.beam, s.at, s.stiffness)

    def d_ds(self, f: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
        """Derivative with respect to the reference arc length, ``(1/jac) grad(f) . tau``."""
        return ufl.dot(ufl.grad(f), self.reference.tau) / self.reference.jac

    def _define_kinematics(self) -> None:
        """MODEL.md eqs. (2)-(4) and (6)."""
        ref = self.reference
        u, q_local, self.mu = ufl.split(self.w)
        self.u = u
        self.q = ufl.as_vector([q_local[0], *(self.B * kin.vector_part(q_local))])
        self.r = ref.r0 + u
        p = kin.multiply(self.q, ref.q0)
        dp = kin.multiply(self.d_ds(self.q), ref.q0) + kin.multiply(self.q, self.d_ds(ref.q0))
        self.Lambda = kin.rotation_matrix(p)
        Lambda0 = kin.rotation_matrix(ref.q0)
        self.Gamma = self.Lambda.T * self.d_ds(self.r) - Lambda0.T * self.d_ds(ref.r0)
        self.K = kin.material_curvature(p, dp) - kin.material_curvature(ref.q0, self.d_ds(ref.q0))
        N = ufl.as_vector([self.C_N[i] * self.Gamma[i] for i in range(3)])
        M = ufl.as_vector([self.C_M[i] * self.K[i] for i in range(3)])
        self.n = self.Lambda * N
        self.m = self.Lambda * M
        self.strain_energy_density = 0.5 * ufl.dot(self.Gamma, N) + 0.5 * ufl.dot(self.K, M)
        self._q_local = q_local

    def _define_forms(self) -> None:
        """Energy (eq. 5 and the dead loads), the gauge constraint and the moments' work."""
        degree = self.scene.solver.degree
        msh, jac, lf = self.beam_mesh.mesh, self.reference.jac, self.load_factor
        # Reduced Gauss quadrature: degree points per cell; locking-free (DESIGN-NOTES).
        self.dx = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": 2 * degree - 1})
        # Gauss-Lobatto points = the Lagrange nodes: the gauge holds node by node.
        dx_nodes = ufl.Measure(
            "dx",
            domain=msh,
            metadata={"quadrature_rule": "GLL", "quadrature_degree": 2 * degree - 1},
        )
        ds = ufl.Measure("ds", domain=msh)
        scene = self.scene

        energy = self.strain_energy_density * jac * self.dx
        if any(any(b.force_per_length) for b in scene.beams):
            energy -= lf * ufl.dot(self.f, self.u) * jac * self.dx
        if any(any(ld.force) for ld in scene.loads):
            energy -= lf * ufl.dot(self.point_force, self.u) * ds
        if any(s.kind == "pivot" and s.stiffness > 0 for s in scene.supports):
            phi = 2 * ufl.atan2(self._q_local[3], self._q_local[0])
            energy += 0.5 * self.pivot_stiffness * phi**2 * ds
        self.energy: ufl.Form = energy
        self.gauge: ufl.Form = self.mu * (ufl.dot(self._q_local, self._q_local) - 1) * dx_nodes

        v = ufl.TestFunction(self.W)
        _, dq_local, _ = ufl.split(v)
        dq = ufl.as_vector([dq_local[0], *(self.B * kin.vector_part(dq_local))])
        work = []
        if any(ld.moment_type == "dead" and any(ld.moment) for ld in scene.loads):
            work.append(lf * ufl.dot(self.dead_moment, kin.spatial_spin(self.q, dq)) * ds)
        if any(ld.moment_type == "follower" and any(ld.moment) for ld in scene.loads):
            work.append(lf * ufl.dot(self.follower_moment, kin.material_spin(self.q, dq)) * ds)
        self.virtual_work: ufl.Form | None = sum(work[1:], work[0]) if work else None
        self._test = v

    def _define_supports(self) -> list[dolfinx.fem.DirichletBC]:
        """Clamp (eq. 8): u = 0, q = 1, mu = 0. Pivot (eq. 9): u = 0, q1 = q2 = 0 in ``B``."""
        W, bm = self.W, self.beam_mesh
        fixed: dict[tuple[int, ...], list[int]] = {}
        for s in self.scene.supports:
            v = bm.end_vertices.get((self._index[s.beam], s.at))
            vertices = [] if v is None else [v]
            comps: list[tuple[int, ...]] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2)]
            if s.kind == "clamp":
                comps += [(1, 0), (1, 3), (2,)]
            for c in comps:
                fixed.setdefault(c, []).extend(vertices)
        bcs = []
        for c, vertices in sorted(fixed.items()):
            V = W.sub(c[0]) if len(c) == 1 else W.sub(c[0]).sub(c[1])
            dofs = dolfinx.fem.locate_dofs_topological(V, 0, np.array(vertices, dtype=np.int32))
            value = 1.0 if c == (1, 0) else 0.0
            bcs.append(dolfinx.fem.dirichletbc(np.float64(value), dofs, V))
        return bcs

    def set_load_factor(self, value: float) -> None:
        """Scale every load by ``value`` (0: reference configuration, 1: full load)."""
        self.load_factor.value = value  # type: ignore[assignment]

    # -- the public forms -------------------------------------------------------------------
    def add_energy(self, term: ufl.Form) -> None:
        """Add an energy term (a UFL functional of ``u``, ``q``, ``r``...) before solving."""
        self._extra_energy.append(term)

    def residual(self) -> ufl.Form:
        """Stationarity of energy + gauge, minus the moments' virtual work: MODEL.md [P]."""
        lagrangian = self.energy + self.gauge
        for term in self._extra_energy:
            lagrangian += term
        F = ufl.derivative(lagrangian, self.w, self._test)
        if self.virtual_work is not None:
            F -= self.virtual_work
        return F

    def jacobian(self, F: ufl.Form) -> ufl.Form:
        """Exact (unsymmetric where moments are dead or follower) tangent of ``F``."""
        return ufl.derivative(F, self.w, ufl.TrialFunction(self.W))

    # -- reading results ---------------------------------------------------------------------
    def end_state(
        self, beam: str, at: str
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Current position (3,) and frame (3, 3), columns d1, d2, d3, at a beam end.

        Collective: the rank owning the end vertex computes, all ranks receive.
        """
        bm = self.beam_mesh
        v = bm.owned_vertex(self._index[beam], at)
        data = np.zeros(3 + 9 + 1)
        if v is not None:
            u = [self.w.x.array[_vertex_dofs(self.W.sub(0).sub(i), v)[0]] for i in range(3)]
            ql = [self.w.x.array[_vertex_dofs(self.W.sub(1).sub(i), v)[0]] for i in range(4)]
            ref = self.reference
            d = _vertex_dofs(ref.r0.function_space, v)[0]
            r0 = ref.r0.x.array.reshape(-1, 3)[d]
            q0 = ref.q0.x.array.reshape(-1, 4)[d]
            cell = bm.mesh.topology.connectivity(0, 1).links(v)[0]
            B = self.B.x.array.reshape(-1, 3, 3)[self.B.function_space.dofmap.list[cell, 0]]
            q = np.concatenate([[ql[0]], B @ np.array(ql[1:])])
            frame = quaternion_to_matrix(q[None])[0] @ quaternion_to_matrix(q0[None])[0]
            data = np.concatenate([r0 + np.array(u), frame.ravel(), [1.0]])
        data = bm.comm.allreduce(data, op=MPI.SUM)
        return data[:3], data[3:12].reshape(3, 3)
