r"""A scene turned into function spaces, data fields and the UFL forms of problem [P].

Unknowns on every node of a beam: the displacement :math:`u = r - r_0` (3), the quaternion
:math:`q` of the rotation from the reference frame (4) and a multiplier :math:`\mu` (1) that
holds :math:`|q| = 1` at the nodes. The frame is :math:`\Lambda = R(q)\,\Lambda_0 = R(q q_0)`
and the strains (MODEL.md eqs. 3-4, in the material frame) are

.. math:: \Gamma = \Lambda^T r' - \Lambda_0^T r_0', \qquad
          K = \mathrm{axial}(\Lambda^T\Lambda') - \mathrm{axial}(\Lambda_0^T\Lambda_0'),

so the discrete reference configuration is exactly stress free. The strain energy (eq. 5) is
:math:`w = \tfrac12 \Gamma\cdot C_N\Gamma + \tfrac12 K\cdot C_M K`, and the internal force and
moment (eq. 6) are :math:`n = \Lambda C_N \Gamma`, :math:`m = \Lambda C_M K`.

Beams live in groups (submeshes, see :mod:`fenicsbeam.geometry`), each with its own mixed
space; joints add six multipliers each (a DG0 field on the point submesh of the joint
vertices, one per *slot* of joints at a vertex), and their constraints and springs are
two-sided point integrals on the parent mesh: the Lagrangian of [P] is

.. math:: \mathcal L = \sum_i \int w_i\,ds - W_{dead} + \sum_{joints} (\lambda\cdot g + Q)
          + \sum_{nodes} \mu (|q|^2 - 1),

and the residual is its variation minus the virtual work of the moments.

The quaternion's vector part is written in a per-beam orthonormal basis ``B`` (identity, or
with its third column along a pivot axis), so that a pivot (eq. 9) is two Dirichlet conditions
on the unknowns instead of a multiplier.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from mpi4py import MPI

import dolfinx
import dolfinx.fem
import numpy as np
import numpy.typing as npt
import ufl
from ufl.coefficient import BaseCoefficient

from fenicsbeam import kinematics as kin
from fenicsbeam.centreline import quaternion_to_matrix
from fenicsbeam.geometry import (
    BeamMesh,
    Group,
    ReferenceFields,
    cellwise,
    chord_fields,
    create_beam_mesh,
    lagrange_element,
)
from fenicsbeam.joints import KINDS, SPRINGS, JointTerms, orthonormal_basis
from fenicsbeam.scene import Load, Scene, SceneError, check_case, check_scene
from fenicsbeam.signature import integrate, make_form

__all__ = ["BeamGroup", "BeamProblem", "Derived", "JointState", "StressPredictor"]


#: Component of the blocked unknown of (field, index): u (0, i), q (1, i), mu (2,).
_COMPONENT = {(0, 0): 0, (0, 1): 1, (0, 2): 2, (1, 0): 3, (1, 1): 4, (1, 2): 5, (1, 3): 6, (2,): 7}
#: a clamped node's unknowns: u = 0, q = 1, mu = 0 (in ``_COMPONENT``'s order)
_CLAMPED = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0])


def _node_condition(
    V: dolfinx.fem.FunctionSpace, vertices: list[int], values: npt.NDArray[np.float64]
) -> dolfinx.fem.DirichletBC:
    """Every component of ``V`` at the nodes of ``vertices`` held at ``values`` (collective).

    One condition for a clamp instead of one per component: each of those made its own
    subspace (a dofmap view and UFL's checks of it).
    """
    dofs = dolfinx.fem.locate_dofs_topological(V, 0, np.array(vertices, dtype=np.int32))
    return dolfinx.fem.dirichletbc(values, dofs, V)


def sum_forms(forms: Sequence[ufl.Form | None]) -> ufl.Form | None:
    """The sum of ``forms`` (``None`` left out) as one form, ``None`` for none.

    ``a + b + c`` would make a form per ``+`` (and UFL walks a form's whole expression to
    list its constants when it makes it); this makes one, which lists them when asked
    (:func:`fenicsbeam.signature.make_form`).
    """
    integrals = [itg for f in forms if f is not None for itg in f.integrals()]
    return make_form(integrals) if integrals else None


def _with_unknown(
    integrals: Sequence[ufl.Integral], f: dolfinx.fem.Function,
    seen: dict[int, tuple[ufl.Integral, frozenset[int]]],
) -> list[ufl.Integral]:  # fmt: skip
    """The ``integrals`` whose integrand contains ``f``.

    The others do not depend on ``f``: their derivative in ``f`` is zero. Left in, they
    would be carried by every block's form to be differentiated to nothing, and hashed
    for its signature on the way: each block of a chain held the whole Lagrangian.
    ``seen`` keeps each integral's coefficients (by ``id``) once they are looked up.
    """
    found = []
    for itg in integrals:
        if id(itg) not in seen:  # (the integral is kept with its entry: its id stays its own)
            seen[id(itg)] = (itg, _coefficient_ids(itg.integrand()))
        if id(f) in seen[id(itg)][1]:
            found.append(itg)
    return found


def _coefficient_ids(expr: ufl.core.expr.Expr) -> frozenset[int]:
    """The ids of the coefficients in ``expr``.

    A walk by ``id``, where UFL's ``extract_coefficients`` keeps the nodes it visited in a
    set, which hashes every node (the JIT's keys no longer need those hashes: see
    :class:`fenicsbeam.signature.Nodes`).
    """
    visited: set[int] = set()
    found: set[int] = set()
    lifo = [expr]
    while lifo:
        e = lifo.pop()
        if id(e) in visited:
            continue
        visited.add(id(e))
        if not e._ufl_is_terminal_:
            lifo.extend(e.ufl_operands)
        elif isinstance(e, BaseCoefficient):
            found.add(id(e))
    return frozenset(found)


def _derivative(
    integrals: Sequence[ufl.Integral], f: dolfinx.fem.Function, v: ufl.Argument
) -> ufl.Form | None:
    """``ufl.derivative(ufl.Form(integrals), f, v)``, ``None`` for no integrals.

    Made integral by integral: the form of ``integrals`` would be made only to be
    differentiated.
    """
    if not integrals:
        return None
    return make_form([itg.reconstruct(ufl.derivative(itg.integrand(), f, v)) for itg in integrals])


def _negative(form: ufl.Form) -> ufl.Form:
    """``-form`` (the same integrals), made by :func:`fenicsbeam.signature.make_form`."""
    return make_form([-itg for itg in form.integrals()])


def _split(
    w: ufl.core.expr.Expr,
) -> tuple[ufl.core.expr.Expr, ufl.core.expr.Expr, ufl.core.expr.Expr]:
    """(u, q, mu) of an 8-component unknown, test or trial function."""
    return ufl.as_vector([w[i] for i in range(3)]), ufl.as_vector([w[i] for i in range(3, 7)]), w[7]


def _vertex_dofs(V: dolfinx.fem.FunctionSpace, vertex: int) -> npt.NDArray[np.int32]:
    """Dofs of ``V`` at a local vertex (not collective: local look-up only)."""
    return dolfinx.fem.locate_dofs_topological(
        V, 0, np.array([vertex], dtype=np.int32), remote=False
    )


def _pivot_axes(scene: Scene) -> dict[int, npt.NDArray[np.float64]]:
    """Pivot axis per beam; raises on scenes the discretisation cannot represent."""
    index = {b.name: i for i, b in enumerate(scene.beams)}
    axes: dict[int, npt.NDArray[np.float64]] = {}
    joint_ends = {(j.parent, "end") for j in scene.joints} | {
        (j.child, "start") for j in scene.joints
    }
    for s in scene.supports:
        if s.kind != "pivot" or s.axis is None:
            continue
        if s.stiffness > 0 and (s.beam, s.at) in joint_ends:
            raise SceneError(
                f"{scene.source}: [[support]] on {s.beam!r} {s.at}: a pivot spring at a joint is "
                "not supported (put the spring in the joint instead)"
            )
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


class Derived:
    """A group's attribute made when first read, with the others of its maker.

    ``Derived()`` is made by ``group.derived()`` (what no form of the model needs: the
    fields written read them, or a user's energy); ``Derived("kinematics")`` by
    ``group.kinematics()``, the UFL kinematics the forms are written in (a set-up whose
    forms come from a recipe, :mod:`fenicsbeam.recipe`, reads none). Each maker runs once
    per group and returns a dict of UFL expressions by attribute name.
    """

    def __init__(self, maker: str = "derived") -> None:
        self.maker = maker

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, group: Any, owner: type | None = None) -> Any:
        if group is None:
            return self
        made = group.__dict__.get(f"_{self.maker}")
        if made is None:
            made = group.__dict__[f"_{self.maker}"] = getattr(group, self.maker)()
        return made[self.name]


class _Forms:
    """A problem's UFL form attribute, made with the others when first read or set.

    ``_define_forms`` makes them all; a value set replaces the one made. A set-up whose
    DOLFINx forms come from a recipe (:mod:`fenicsbeam.recipe`) makes none.
    """

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, problem: Any, owner: type | None = None) -> Any:
        if problem is None:
            return self
        made = problem.__dict__
        if "_forms_made" not in made:
            made["_forms_made"] = True  # (before: its assignments are then plain)
            try:
                problem._define_forms()
            except BaseException:
                del made["_forms_made"]
                raise
        return made[self.name]

    def __set__(self, problem: Any, value: Any) -> None:
        if "_forms_made" not in problem.__dict__:
            self.__get__(problem)  # (made first, so that making them does not undo this)
        problem.__dict__[self.name] = value


@dataclass
class BeamGroup:
    """The unknowns and UFL kinematics of one group of beams.

    The UFL attributes (all but ``group``, ``W``, ``w``, ``reference`` and ``dx``) are made
    when first read (:class:`Derived`).

    Attributes:
        group: its mesh and maps.
        W: space of (u, q, mu) on the group's mesh: Lagrange with 8 components per node.
        w: the unknown function.
        reference: reference position and frame fields.
        dx: beam measure of this group (reduced Gauss; multiply by ``jac`` for ds).
        kinematics: makes the UFL attributes below (once; :class:`Derived`).
        u, q, r, mu: displacement, spatial rotation quaternion, position, gauge multiplier.
        q_local: the unknowns' quaternion (vector part in the beam's basis ``B``).
        Lambda: current frame [d1, d2, d3], shape (3, 3).
        Gamma, K: material strains, shape (3,).
        n, m: spatial internal force and moment, shape (3,).
        strain_energy_density: w of eq. (5), per unit reference length.
        test, dq: the test function of ``W`` and the variation of ``q``.
        strains: the pairs (stiffness, strain) of the six components of Gamma and K, as
            functions of any unknown of the space (``w = 1/2 sum C e^2``).
        derived: makes ``Lambda``, ``n``, ``m`` (:class:`Derived`).
    """

    group: Group
    W: dolfinx.fem.FunctionSpace
    w: dolfinx.fem.Function
    reference: ReferenceFields
    dx: ufl.Measure
    kinematics: Callable[[], dict[str, Any]]

    u = Derived("kinematics")
    q_local = Derived("kinematics")
    q = Derived("kinematics")
    r = Derived("kinematics")
    mu = Derived("kinematics")
    Gamma = Derived("kinematics")
    K = Derived("kinematics")
    strain_energy_density = Derived("kinematics")
    test = Derived("kinematics")
    dq = Derived("kinematics")
    strains = Derived("kinematics")
    derived = Derived("kinematics")
    Lambda = Derived()
    n = Derived()
    m = Derived()


@dataclass(frozen=True)
class JointState:
    """What a user reads off a joint (current configuration).

    Attributes:
        angle: relative rotation about the hinge axis (rad, signed; total angle for a
            spherical joint).
        slide: separation along the slide axis (length).
        force: internal force transmitted at the joint (= n at the child's start), (3,).
        moment: internal moment at the joint (= m at the child's start), (3,).
        position_gap: constrained components of g_r (should vanish), (3,).
        rotation_gap: constrained components of g_theta (should vanish), (3,).
        multipliers: the joint's six multipliers (position, then rotation constraints).
    """

    angle: float
    slide: float
    force: npt.NDArray[np.float64]
    moment: npt.NDArray[np.float64]
    position_gap: npt.NDArray[np.float64]
    rotation_gap: npt.NDArray[np.float64]
    multipliers: npt.NDArray[np.float64]


class StressPredictor:
    r"""The iterates that the ``"mip"`` tangent linearises about, per group.

    Before each Newton matrix, :meth:`advance` sets ``previous`` to the last iterate
    :math:`x_k` and ``step`` to :math:`x - x_k` (the current state minus it): the predicted
    stresses are :math:`C(\varepsilon(x_k) + d\varepsilon(x_k)[x - x_k])`. :meth:`anchor`
    marks the current state as converged: the next matrix is linearised about it, and
    :meth:`restart` goes back there (a new attempt from that state). A matrix assembled
    right after :meth:`anchor` at that state is the exact tangent.
    """

    def __init__(self, unknowns: list[dolfinx.fem.Function]):
        self.unknowns = unknowns
        self.previous = [
            dolfinx.fem.Function(f.function_space, name=f"{f.name}_previous") for f in unknowns
        ]
        self.step = [
            dolfinx.fem.Function(f.function_space, name=f"{f.name}_step") for f in unknowns
        ]
        for f, previous in zip(unknowns, self.previous, strict=True):
            previous.x.array[:] = f.x.array  # (the boundary lifting assembles with these too)
        self._track(unknowns)

    def _track(self, functions: list[dolfinx.fem.Function]) -> None:
        """Hold the anchored and the last iterate as copies of ``functions``' arrays."""
        self.tracked = functions
        self._anchor = [f.x.array.copy() for f in functions]
        self._last = [a.copy() for a in self._anchor]

    def anchor(self) -> None:
        """The current state is the one to linearise about (a converged one)."""
        for a, last, f in zip(self._anchor, self._last, self.tracked, strict=True):
            a[:] = f.x.array
            last[:] = f.x.array

    def restart(self) -> None:
        """Linearise the next matrix about the anchored state again."""
        for a, last in zip(self._anchor, self._last, strict=True):
            last[:] = a

    def advance(self) -> None:
        """Before a Newton matrix at the current state: move the last iterate on."""
        if "_arrays" not in self.__dict__:  # (the functions' arrays, read once)
            self._arrays = [
                (f.x.array, previous.x.array, step.x.array)
                for f, previous, step in zip(self.unknowns, self.previous, self.step, strict=True)
            ]
        for (f, previous, step), last in zip(self._arrays, self._last, strict=True):
            previous[:] = last
            np.subtract(f, last, out=step)
            last[:] = f


class ChainProblem:
    """What the 3D and the planar problems of a chain share.

    Data at beam ends, the block structure, the entity maps, the soft-joint checks and the
    end state.

    Subclasses set the attributes below and define ``_node_state``.
    """

    scene: Scene
    beam_mesh: BeamMesh
    groups: list[Any]
    multipliers: list[dolfinx.fem.Function]
    tau: dolfinx.fem.Function
    jac: dolfinx.fem.Function
    load_factor: dolfinx.fem.Constant
    _zero: dolfinx.fem.Constant
    _index: dict[str, int]
    _extra_energy: list[ufl.Form]

    bcs: list[dolfinx.fem.DirichletBC]
    # the UFL forms of the model (``_define_forms``, when first read): the strain energy of
    # each group, the rest of the energy, their sum, the gauge; per group, the gauge's
    # multiplier and condition at the nodes (``None``: no gauge); per unknown block, the
    # moments' virtual work
    strain_energy = _Forms()
    other_energy = _Forms()
    energy = _Forms()
    gauge = _Forms()
    _gauge_parts = _Forms()
    virtual_work = _Forms()

    def _node_state(self, beam: int, vertex: int) -> tuple[npt.NDArray[np.float64], ...]:
        """Position, rotation and frame at a vertex the rank owns (subclasses)."""
        raise NotImplementedError

    def _define_group(self, group: Group) -> Any:
        raise NotImplementedError

    def structure(self) -> tuple[Any, ...] | None:
        """What the forms' code reads of the scene besides the values it writes into data.

        The key of :mod:`fenicsbeam.recipe`: two problems with equal structures have the
        same forms up to their data, which :meth:`form_objects` names. Each item is a
        decision of the code that makes the kinematics, the forms and the Newton matrix, or
        of the solver's: the problem's class, the solver's options (degree, tangent, path,
        stability, formulation), the load terms, the supports' and joints' kinds, the
        joints' integrals (slot, groups), the groups, the mesh's geometry, and the
        subclass's own (:meth:`_structure`). ``None`` (no recipe) with a user's energy or
        forms made already (:meth:`_own_forms`).
        """
        own = self._structure()
        if own is None or self._own_forms():
            return None
        scene, msh = self.scene, self.beam_mesh.mesh
        return (
            type(self).__qualname__, repr(scene.solver), tuple(sorted(self._terms)),
            tuple(s.kind for s in scene.supports), tuple(j.kind for j in scene.joints),
            tuple(self._joints_integrated), len(self.groups), len(self.multipliers),
            tuple(g.group.entity_map is None for g in self.groups),
            msh.geometry.cmaps[0].degree, msh.geometry.dim, msh.topology.cell_name(), own,
        )  # fmt: skip

    def _structure(self) -> tuple[Any, ...] | None:
        """The subclass's own items of :meth:`structure` (``None``: no recipe)."""
        return None

    def form_objects(self) -> dict[str, Any]:
        """The DOLFINx objects the forms take, by name (:mod:`fenicsbeam.recipe`).

        Meshes, spaces, functions, constants and subdomain data: a problem of the same
        :meth:`structure` has an object of each name, in the same role. The subclass's own
        data come from :meth:`_form_data`.
        """
        objects: dict[str, Any] = {
            "mesh": self.beam_mesh.mesh._cpp_object, "cell_tags": self._cell_tags,
            "facet_tags": self.beam_mesh.facet_tags, "joint_entities": self._joint_entities,
            "tau": self.tau, "jac": self.jac, "load_factor": self.load_factor,
            "zero": self._zero, **self._form_data(),
        }  # fmt: skip
        predictor = self.predictor
        for i, g in enumerate(self.groups):
            objects |= {f"W{i}": g.W, f"w{i}": g.w, f"r0_{i}": g.reference.r0}
            objects |= {f"q0_{i}": g.reference.q0}
        for i, (previous, step) in enumerate(zip(predictor.previous, predictor.step, strict=True)):
            objects |= {f"previous{i}": previous, f"step{i}": step}
        for k, (lam, data) in enumerate(zip(self.multipliers, self._slot_data, strict=True)):
            objects |= {f"lambda{k}": lam, f"Lambda{k}": lam.function_space}
            objects |= {f"{key}{k}": f for key, f in data.items()}
        return objects

    def _form_data(self) -> dict[str, Any]:
        """The subclass's own data of :meth:`form_objects`, by name."""
        raise NotImplementedError

    def _own_forms(self) -> bool:
        """Forms a recipe would not hold: a user's energy, or the UFL forms made already.

        Read, or replaced, before the solver: the solver then takes them as they are
        (:class:`_Forms`).
        """
        return bool(self._extra_energy) or "_forms_made" in self.__dict__

    def _define_joint_data(self) -> list[dolfinx.fem.Function]:
        raise NotImplementedError

    def _define_forms(self) -> None:
        raise NotImplementedError

    def _define_supports(self) -> list[dolfinx.fem.DirichletBC]:
        raise NotImplementedError

    def _inactive_multiplier_bc(self, slot: int, c: int) -> dolfinx.fem.DirichletBC:
        """Zero on component ``c`` of the slot's multipliers where no joint has it (now)."""
        raise NotImplementedError

    def _define_inactive_multipliers(self) -> list[dolfinx.fem.DirichletBC]:
        """Multipliers of the constraints a joint does not have (now) are held at zero."""
        self.stops: dict[int, float] = {}
        self._multiplier_bc_index: dict[tuple[int, int], int] = {}
        bcs: list[dolfinx.fem.DirichletBC] = []
        for slot, lam in enumerate(self.multipliers):
            for c in range(lam.function_space.dofmap.index_map_bs):
                self._multiplier_bc_index[(slot, c)] = len(self.bcs) + len(bcs)
                bcs.append(self._inactive_multiplier_bc(slot, c))
        return bcs

    def residual(self, *, strain: bool = True, gauge: bool = True) -> list[ufl.Form | None]:
        """Stationarity of the Lagrangian minus the moments' virtual work: MODEL.md [P].

        One form per unknown (the groups', then the joint multipliers'); ``strain=False``
        leaves the beams' strain energy out and ``gauge=False`` the gauge (the rest of the
        Jacobian of the ``"mip"`` tangent), which may leave a form with nothing in it
        (``None``).
        """
        terms = list(self.strain_energy) if strain else []
        terms += [t for t in (self.other_energy, self.gauge if gauge else None) if t is not None]
        terms += self._extra_energy
        tests = [g.test for g in self.groups] + [
            ufl.TestFunction(m.function_space) for m in self.multipliers
        ]
        lagrangian = [itg for t in terms for itg in t.integrals()]
        seen: dict[int, tuple[ufl.Integral, frozenset[int]]] = {}
        forms: list[ufl.Form | None] = []
        for f, v, vw in zip(self.form_unknowns, tests, self.virtual_work, strict=True):
            F = _derivative(_with_unknown(lagrangian, f, seen), f, v)  # (only f's terms)
            forms.append(F if vw is None else sum_forms([F, _negative(vw)]))
        return forms

    @property
    def symmetric_tangent(self) -> bool:
        """The Newton matrix is symmetric: every term of the residual is an energy's.

        Forces, distributed forces, springs, the joints' conditions, the gauge and added
        energies are; so is the ``"mip"`` tangent's strain part, and the half-angle chain
        rule keeps it. The virtual work of 3D moments, dead or follower, is not.
        """
        return all(w is None for w in self.virtual_work)

    @property
    def uses_mip(self) -> bool:
        """Newton runs on the ``"mip"`` tangent: asked for, and on the load path.

        Arc length keeps the exact tangent: its arcs follow the path's curvature through the
        iteration counts, which the ``"mip"`` tangent keeps low even next to a limit point.
        """
        opts = self.scene.solver
        return opts.tangent == "mip" and opts.path == "load"

    @property
    def predictor(self) -> StressPredictor:
        """The iterates the ``"mip"`` tangent linearises about (made on first use).

        Without :attr:`uses_mip` it holds nothing and does nothing.
        """
        if "_predictor" not in self.__dict__:
            unknowns = [g.w for g in self.groups] if self.uses_mip else []
            self._predictor = StressPredictor(unknowns)
        return self._predictor

    def jacobian(self, F: list[ufl.Form | None]) -> list[list[ufl.Form | None]]:
        r"""The Newton matrix of the residual ``F``, block by block.

        With ``tangent = "exact"``, the derivative of ``F`` (unsymmetric in 3D where moments
        are dead or follower). With ``"mip"`` (the default), the beams' strain energy
        contributes, instead of its second derivative,

        .. math:: \int (C\,d\varepsilon[\Delta])\cdot d\varepsilon[\delta]
                  + \hat\sigma\cdot d^2\varepsilon[\delta, \Delta]\,ds, \qquad
                  \hat\sigma = C\,(\varepsilon(x_k) + d\varepsilon(x_k)[x - x_k]),

        the stress resultants predicted linearly from the last iterate :math:`x_k`
        (:class:`StressPredictor`) in place of :math:`C\varepsilon(x)`: Newton on the
        mixed (Hellinger-Reissner) problem with the stresses condensed at the integration
        points, whose discrete solution is the displacement problem's (Magisano, Leonetti &
        Garcea 2017). At a converged state the two matrices agree; far from it the
        prediction keeps the first iterates of a stiff beam from the huge axial forces of
        the nonlinear strains, and Newton converges in far fewer iterations.

        The gauge :math:`\mu\,c(q)`, :math:`c = |q|^2 - 1` at the nodes, enters the ``"mip"``
        matrix by its condition's rows and columns only,
        :math:`\delta\mu\, c'[\Delta] + \Delta\mu\, c'[\delta]`, without the multiplier's
        curvature :math:`\mu\, c''[\delta, \Delta] = 2\mu\,\delta q\cdot\Delta q`
        (:meth:`_gauge_tangent`). At an equilibrium :math:`\mu` is the radial part of the
        node's energy gradient, which vanishes where scaling the node's quaternion leaves
        the energy unchanged; an iterate's :math:`\mu` takes up the work of the
        out-of-balance moments on the last step instead, and its curvature then weakens or
        inverts the rotational stiffness of the next matrix. Without it a 3D roll-up takes a
        quarter turn per load step (``benchmarks/bench_robustness.py``, "Turns"). With
        ``stability`` the matrix keeps it: the unstable modes are counted on the exact
        tangent.

        Which blocks are non-zero follows from the joints (a group with itself, two groups
        sharing a joint, a group and the multipliers of its joints); with user-added
        energies, which may couple anything, UFL decides (slower: it expands derivatives).
        """
        mip = self.uses_mip
        lean = mip and not self.scene.solver.stability and any(self._gauge_parts)
        if mip:
            F = self.residual(strain=False, gauge=not lean)
        coupled = self._coupling() if not self._extra_energy else None
        seen: dict[int, tuple[ufl.Integral, frozenset[int]]] = {}
        blocks: list[list[ufl.Form | None]] = []
        for i, Fi in enumerate(F):
            row: list[ufl.Form | None] = []
            for j, f in enumerate(self.form_unknowns):
                if coupled is not None and (i, j) not in coupled:
                    row.append(None)
                    continue
                trial = ufl.TrialFunction(f.function_space)
                Jij: ufl.Form | None = None
                if Fi is not None and coupled is None:
                    Jij = ufl.derivative(Fi, f, trial)
                elif Fi is not None:  # (the terms of Fi without f left out)
                    Jij = _derivative(_with_unknown(Fi.integrals(), f, seen), f, trial)
                if coupled is None and Jij is not None:
                    Jij = ufl.algorithms.expand_derivatives(Jij)
                    Jij = None if Jij.empty() else Jij
                if mip and i == j and i < len(self.groups):
                    Jij = sum_forms([Jij, self._strain_tangent(i)])
                    if lean:
                        Jij = sum_forms([Jij, self._gauge_tangent(i)])
                row.append(Jij)
            blocks.append(row)
        return blocks

    def mip_residual(self, F: list[ufl.Form | None]) -> list[ufl.Form | None]:
        r"""The residual with the ``"mip"`` tangent's predicted stresses (one form per block).

        The beams' strain energy contributes :math:`\int \hat\sigma\cdot d\varepsilon[\delta]`
        (see :meth:`jacobian`) instead of :math:`\int C\varepsilon\cdot d\varepsilon[\delta]`;
        the multipliers' rows are those of ``F`` (:meth:`residual`'s). The reduced Newton
        matrix of the planar ``"half-angle"`` problem takes its second-derivative term of
        the nodal map from it (:mod:`fenicsbeam.reduced`), so that large strains of an
        iterate do not enter it.
        """
        G = len(self.groups)
        other = self.residual(strain=False)
        work = []
        for i, g in enumerate(self.groups):
            density: Any = 0
            for _, e, predicted in self._predicted_stresses(i):
                density += predicted * ufl.derivative(e, g.w, g.test)
            work.append(sum_forms([other[i], integrate(density * self.jac, g.dx)]))
        return work + F[G:]

    def _predicted_stresses(self, i: int) -> list[tuple[Any, Any, Any]]:
        """(C, e, C (e_k + de_k[x - x_k])) of each strain of group ``i`` (``"mip"``).

        Made once per group: the matrix and the half-angle residual share them (UFL
        expressions of the last iterate's kinematics are a good part of the set-up).
        """
        made = self.__dict__.setdefault("_predicted", {})
        if i not in made:
            g = self.groups[i]
            previous, step = self.predictor.previous[i], self.predictor.step[i]
            made[i] = [
                (C, e, C * (e_k + ufl.derivative(e_k, previous, step)))
                for (C, e), (_, e_k) in zip(g.strains(g.w), g.strains(previous), strict=True)
            ]
        return made[i]

    def _gauge_tangent(self, i: int) -> ufl.Form | None:
        """The gauge's block of the ``"mip"`` matrix of group ``i``: no multiplier curvature."""
        parts = self._gauge_parts[i]
        if parts is None:
            return None
        g = self.groups[i]
        mu, c = parts
        trial = ufl.TrialFunction(g.W)
        bordered = ufl.derivative(mu, g.w, g.test) * ufl.derivative(c, g.w, trial)
        bordered += ufl.derivative(mu, g.w, trial) * ufl.derivative(c, g.w, g.test)
        return integrate(bordered, self._dx_nodes(i))

    def _strain_tangent(self, i: int) -> ufl.Form:
        """The strain energy's block of the ``"mip"`` tangent of group ``i``."""
        g = self.groups[i]
        trial = ufl.TrialFunction(g.W)
        density: Any = 0
        for C, e, predicted in self._predicted_stresses(i):
            de = ufl.derivative(e, g.w, g.test)
            density += C * ufl.derivative(e, g.w, trial) * de
            density += predicted * ufl.derivative(de, g.w, trial)
        return integrate(density * self.jac, g.dx)

    def _slot_functions(
        self, point_mesh: dolfinx.mesh.Mesh, slot: int, shapes: dict[str, tuple[int, ...]]
    ) -> dict[str, dolfinx.fem.Function]:
        """One DG0 function per entry of ``shapes`` (value shape) on a slot's point mesh."""
        space = self.beam_mesh.space
        return {
            key: dolfinx.fem.Function(space(point_mesh, ("DG", 0, shape)), name=f"{key}_{slot}")
            for key, shape in shapes.items()
        }

    def _define_measures(self) -> None:
        """Beam measures: reduced Gauss, Gauss-Lobatto at the nodes, the beam ends.

        Reduced Gauss (``degree`` points per cell) keeps slender beams free of locking; the
        Gauss-Lobatto points are the nodes, where the gauge holds.
        """
        msh, bm = self.beam_mesh.mesh, self.beam_mesh
        self._cell_tags = cell_tags = dolfinx.mesh.meshtags(
            msh, 1, np.arange(len(bm.cell_beam), dtype=np.int32), bm.cell_group()
        )
        degree = self.scene.solver.degree
        self._dx = ufl.Measure(
            "dx", domain=msh, subdomain_data=cell_tags,
            metadata={"quadrature_degree": 2 * degree - 1},
        )  # fmt: skip
        self._dx_nodes = ufl.Measure(
            "dx", domain=msh, subdomain_data=cell_tags,
            metadata={"quadrature_rule": "GLL", "quadrature_degree": 2 * degree - 1},
        )  # fmt: skip
        self._ds = ufl.Measure("ds", domain=msh, subdomain_data=bm.facet_tags)

    def _define_unknowns_and_forms(self) -> None:
        """Groups, joint multipliers, joint measure and boundary conditions, in that order.

        The UFL forms are made when first read (:class:`_Forms`).
        """
        self.groups = [self._define_group(g) for g in self.beam_mesh.groups]
        self.multipliers = self._define_joint_data()
        self._extra_energy = []
        self._joints_integrated = self._joint_measure()
        self.bcs = self._define_supports()
        self.bcs += self._define_inactive_multipliers()

    _ROTATIONAL = ("revolute_sine", "revolute_linear", "spherical")

    def _joint_ends(self) -> dict[tuple[str, str], tuple[int, int]]:
        """Beam ends at joints -> (joint carrying their loads, side 0 parent / 1 child)."""
        ends: dict[tuple[str, str], tuple[int, int]] = {}
        for i, j in enumerate(self.scene.joints):
            ends.setdefault((j.parent, "end"), (i, 0))
            ends[(j.child, "start")] = (i, 1)
        return ends

    def _at_vertex(self, f: dolfinx.fem.Function, beam: str, at: str, value: npt.ArrayLike) -> None:
        v = self.beam_mesh.end_vertices.get((self._index[beam], at))
        if v is not None:
            dof = _vertex_dofs(f.function_space, v)
            bs = f.function_space.dofmap.bs
            f.x.array.reshape(-1, bs)[dof] += np.asarray(value)

    def d_ds(self, f: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
        """Derivative with respect to the reference arc length, ``(1/jac) grad(f) . tau``."""
        return ufl.dot(ufl.grad(f), self.tau) / self.jac

    def _joint_measure(self) -> list[tuple[int, int, int, int]]:
        """Integration ids of the joints: (id, slot, parent group, child group)."""
        bm, scene = self.beam_mesh, self.scene
        entities: dict[tuple[int, int, int], list[int]] = {}
        c2v = bm.mesh.topology.connectivity(1, 0)
        for site in bm.joints:
            j = scene.joints[site.joint]
            a = bm.beam_group[self._index[j.parent]]
            b = bm.beam_group[self._index[j.child]]
            key = (site.slot, a, b)
            items = entities.setdefault(key, [])
            if site.owned:  # integrate each joint once
                lp = list(c2v.links(site.parent_cell)).index(site.vertex)
                lc = list(c2v.links(site.child_cell)).index(site.vertex)
                items += [site.parent_cell, lp, site.child_cell, lc]
        ids = sorted(entities)
        self._joint_entities = [
            (i, np.array(entities[key], dtype=np.int32)) for i, key in enumerate(ids)
        ]
        self._dS = ufl.Measure("dS", domain=bm.mesh, subdomain_data=self._joint_entities)
        return [(i, *key) for i, key in enumerate(ids)]

    def spring_scale(self) -> float:
        """A stiffness as stiff as the beams: max EI / L (moment per radian)."""
        return max(
            max(b.section.moment_stiffness()) / c.length
            for b, c in zip(self.scene.beams, self.beam_mesh.curves, strict=True)
        )

    def has_soft_rotations(self, ratio: float = 1e-2) -> bool:
        """Some joint or pivot turns with less than ``ratio`` of :meth:`spring_scale`."""
        limit = ratio * self.spring_scale()
        for j in self.scene.joints:
            springs = KINDS[j.kind].springs(j)
            if any(springs[n] < limit for n in self._ROTATIONAL if n in springs):
                return True
        return any(s.kind == "pivot" and s.stiffness < limit for s in self.scene.supports)

    def soft_swing(self, ratio: float = 1e-2) -> float:
        """Radians a soft spring (:meth:`has_soft_rotations`) turns in the linear response.

        The moment that the full load applies about each soft hinge or pivot in the
        reference configuration (the loads beyond a joint, or of the whole chain about a
        pivot; a distributed force as its resultant at the beam's middle), about its axis
        (all of it for a spherical joint), over its stiffness; the largest. Links held by a
        support beyond the spring too do not swing. 0 without soft springs, infinite for a
        free one that the load turns: how far Newton's first step from the reference
        configuration swings a link. Sums over the joint tree, beams to root: O(beams).
        """
        if not self.has_soft_rotations(ratio):
            return 0.0
        stiffness, swing = self._swings()
        soft = stiffness < ratio * self.spring_scale()
        return float(swing[soft].max(initial=0.0))

    def _swings(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Per spring (a joint's softest rotational one, a pivot's): stiffness and swing.

        See :meth:`soft_swing`. Made once per scene (the solver asks twice per solve), the
        springs' moments all at once: a ``np.cross`` per spring, twice per solve, cost the
        100-link chain's solve 4 ms (``bench_scenes.py``: 78.9 -> 75.1 ms).
        """
        kept = self.__dict__.get("_swing_of")
        if kept is not None and kept[0] is self.scene:
            return kept[1]
        scene, curves = self.scene, self.beam_mesh.curves
        index = self._index
        count = len(scene.beams)
        # per beam: resultant force, its moment about the origin plus the moments, supports
        force, moment = np.zeros((count, 3)), np.zeros((count, 3))
        supports = np.zeros(count, dtype=np.int64)
        ends = {}
        for i, (b, c) in enumerate(zip(scene.beams, curves, strict=True)):
            ends[(b.name, "start")], ends[(b.name, "end")] = c.position(np.array([0.0, c.length]))
            if any(b.force_per_length):
                F = c.length * np.asarray(b.force_per_length, dtype=np.float64)
                force[i] += F
                moment[i] += np.cross(c.position(np.array([c.length / 2]))[0], F)
        for ld in scene.loads:
            i = index[ld.beam]
            force[i] += ld.force
            moment[i] += np.cross(ends[(ld.beam, ld.at)], ld.force) + np.asarray(ld.moment)
        for sup in scene.supports:
            supports[index[sup.beam]] += 1
        parent = np.full(count, -1)
        for j in scene.joints:
            parent[index[j.child]] = index[j.parent]
        order: list[int] = []  # parents before children
        children: list[list[int]] = [[] for _ in range(count)]
        for i in range(count):
            if parent[i] >= 0:
                children[parent[i]].append(i)
        stack = [i for i in range(count) if parent[i] < 0]
        while stack:
            order.append(i := stack.pop())
            stack.extend(children[i])
        for i in reversed(order):  # subtree sums, children first
            if parent[i] >= 0:
                force[parent[i]] += force[i]
                moment[parent[i]] += moment[i]
                supports[parent[i]] += supports[i]
        root = np.arange(count)
        for i in order:
            if parent[i] >= 0:
                root[i] = root[parent[i]]
        # the springs: the links beyond them, the points they turn about, their unit axes
        # (0: a spherical joint, the whole moment) and stiffnesses
        beyond, about, axes, stiffness = [], [], [], []
        for j in scene.joints:
            values = KINDS[j.kind].springs(j)
            rotational = [values[n] for n in self._ROTATIONAL if n in values]
            child = index[j.child]
            if rotational and not supports[child]:  # (held beyond the joint too: no swing)
                axis = None if j.kind == "spherical" else KINDS[j.kind].hinge_axis(j)
                beyond.append(child)
                about.append(ends[(j.child, "start")])
                axes.append(axis)
                stiffness.append(min(rotational))
        for sup in scene.supports:
            r = root[index[sup.beam]]
            if sup.kind == "pivot" and supports[r] == 1:
                beyond.append(r)
                about.append(ends[(sup.beam, sup.at)])
                axes.append(sup.axis if sup.axis is not None else (0.0, 0.0, 1.0))
                stiffness.append(sup.stiffness)
        k = np.array(stiffness, dtype=np.float64)
        swing = np.zeros(len(k))
        if len(k):
            rows = np.array(beyond, dtype=np.int64)
            m = moment[rows] - np.cross(np.array(about), force[rows])  # about the spring
            unit = np.array([np.zeros(3) if a is None else np.asarray(a) / np.linalg.norm(a)
                             for a in axes])  # fmt: skip
            spherical = np.array([a is None for a in axes])
            size = np.where(spherical, np.linalg.norm(m, axis=1), np.abs((m * unit).sum(axis=1)))
            free = np.where(size > 0, np.inf, 0.0)  # (a free spring the load turns: infinite)
            swing = np.where(k > 0, size / np.where(k > 0, k, 1.0), free)
        self._swing_of = (scene, (k, swing))
        return k, swing

    @property
    def form_unknowns(self) -> list[dolfinx.fem.Function]:
        """The functions the forms are written on: the groups' ``w``, the multipliers."""
        return [g.w for g in self.groups] + self.multipliers

    @property
    def unknowns(self) -> list[dolfinx.fem.Function]:
        """What Newton solves for (here :attr:`form_unknowns`), block by block."""
        return self.form_unknowns

    @property
    def reduced(self) -> bool:
        """Newton's unknowns differ from the forms' (see :mod:`fenicsbeam.reduced`)."""
        return False

    def sync(self) -> None:
        """Update the forms' unknowns after Newton's changed (nothing to do here)."""

    def set_load_factor(self, value: float) -> None:
        """Scale every load by ``value`` (0: reference configuration, 1: full load).

        On a load path between two load cases (:meth:`start_load_path`) the loads are
        ``(1 - value)`` times the first plus ``value`` times the second instead.
        """
        self.current_load_factor = value
        if self._load_path is None:
            self.load_factor.value = value  # type: ignore[assignment]
            return
        self.load_factor.value = 1.0  # type: ignore[assignment]
        for f, (a, b) in zip(self._load_functions(), self._load_path, strict=True):
            np.add(a, value * (b - a), out=f.x.array)

    # -- load cases -------------------------------------------------------------------------

    #: the load factor last set (:meth:`set_load_factor`)
    current_load_factor: float = 0.0
    #: per load function, its values at load factors 0 and 1 (:meth:`start_load_path`)
    _load_path: list[tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]] | None = None
    #: the load terms the forms were built with (:meth:`load_terms`)
    _terms: frozenset[str]
    _joint_end_map: dict[tuple[str, str], tuple[int, int]]
    _joint_loads: dict[int, npt.NDArray[np.float64]]
    _slot_data: list[dict[str, dolfinx.fem.Function]]
    pivot_stiffness: dolfinx.fem.Function

    def _load_functions(self) -> list[dolfinx.fem.Function]:
        """The data functions the loads are written in (subclasses)."""
        raise NotImplementedError

    def _terms_of(self, load: Load) -> set[str]:
        """The load terms of the forms that ``load`` needs (subclasses)."""
        raise NotImplementedError

    def _assign_loads(self) -> None:
        """Write the loads of :attr:`scene` into the load functions (subclasses)."""
        raise NotImplementedError

    def _assign_sections(self) -> None:
        """Write the sections of :attr:`scene` into the stiffness data (subclasses)."""
        raise NotImplementedError

    def _assign_springs(self) -> None:
        """Write the joints' spring stiffnesses of :attr:`scene` into the slots' data."""
        raise NotImplementedError

    def _check_loads(self, scene: Scene) -> None:
        """Raise if a load of ``scene`` cannot be applied (the planar problem: off its plane)."""

    def load_terms(self, scene: Scene) -> frozenset[str]:
        """The load terms that the forms of ``scene`` need.

        ``"force_per_length"``, ``"force"``, the moments, ``"joint loads"``...: the forms
        have exactly these, so a load case (:meth:`update`) may use any of them, at
        any value, and no other.
        """
        terms = set()
        if any(any(b.force_per_length) for b in scene.beams):
            terms.add("force_per_length")
        for load in scene.loads:
            terms |= self._terms_of(load)
        return frozenset(terms)

    def update(self, scene: Scene) -> None:
        """Take the loads and stiffnesses of ``scene``, a case of this problem (not collective).

        ``scene`` is :attr:`scene` with other point loads and distributed forces, sections,
        spring stiffnesses and end stops (:func:`fenicsbeam.scene.check_case`): the forms
        are not rebuilt, their data change. The load factor is left as it was, and a load
        path started by :meth:`start_load_path` ends.

        Raises:
            SceneError: (a ValueError) naming what differs, or the load or beam that needs
                a load term the forms lack (the problem's scene had no such load): make a
                new problem for it.

        """
        self.check_case(scene)
        self.scene = scene
        self._load_path = None
        for f in self._load_functions():
            f.x.array[:] = 0.0
        self._assign_loads()
        self._assign_joint_loads()
        self.set_load_factor(self.current_load_factor)
        self._assign_sections()
        self._assign_springs()
        self._assign_pivot_springs()
        for name in ("_springs0", "_pivot0", "_pivot_mask"):  # stiffen_rotations' base
            self.__dict__.pop(name, None)

    def check_case(self, scene: Scene) -> None:
        """Raise unless ``scene`` is a case of this problem (:meth:`update`); changes nothing.

        Raises:
            SceneError: (a ValueError) naming what differs, or the load or beam that needs
                a load term the forms lack.

        """
        check_case(self.scene, scene)
        for i, b in enumerate(scene.beams):
            if any(b.force_per_length) and "force_per_length" not in self._terms:
                raise SceneError(
                    f"{scene.locate('beam', i, 'force_per_length')}: [[beam]] {b.name!r}: "
                    "force_per_length, but the problem's scene had no distributed force, so "
                    "its forms have none: make a new problem for this case"
                )
        for i, load in enumerate(scene.loads):
            missing = sorted(self._terms_of(load) - self._terms)
            if missing:
                what = missing[0].removeprefix("joint ")
                where = "a joint" if missing[0].startswith("joint") else "a free end"
                what = "load" if what == "loads" else what
                raise SceneError(
                    f"{scene.locate('load', i)}: [[load]] #{i + 1} on {load.beam!r} {load.at}: "
                    f"a {what} at {where}, but the problem's scene had none, so its forms "
                    "have no such term: make a new problem for this case"
                )
        self._check_loads(scene)

    def load_values(self) -> list[npt.NDArray[np.float64]]:
        """Copies of the load functions' values at the current load factor."""
        return [f.x.array * float(self.load_factor.value) for f in self._load_functions()]

    def start_load_path(self, start: list[npt.NDArray[np.float64]]) -> None:
        """A load path from the loads ``start`` (:meth:`load_values`) to :attr:`scene`'s.

        Load factor 0 applies ``start``, 1 the scene's loads, every load linear in between.
        It ends at the next :meth:`update`.
        """
        self._load_path = None
        self.set_load_factor(1.0)
        self._load_path = [
            (a, f.x.array.copy()) for f, a in zip(self._load_functions(), start, strict=True)
        ]
        self.set_load_factor(0.0)

    def _assign_joint_loads(self) -> None:
        """Write :attr:`_joint_loads` into the slots' ``loads`` data (zero elsewhere)."""
        self._write_sites("loads", lambda site: self._joint_loads.get(site.joint, 0.0))

    def _write_sites(self, key: str, value: Callable[[Any], npt.ArrayLike]) -> None:
        """Write ``value(site)`` at every joint site this rank has, in the slots' ``key``."""
        for site in self.beam_mesh.joints:
            if site.vertex < 0:
                continue
            f = self._slot_data[site.slot][key]
            bs = f.function_space.dofmap.bs
            dof = f.function_space.dofmap.list[self._slot_cells(site.slot)[site.vertex], 0]
            f.x.array[dof * bs : (dof + 1) * bs] = value(site)

    def _assign_pivot_springs(self) -> None:
        """Write the pivots' spring stiffnesses of :attr:`scene` (zero elsewhere)."""
        self.pivot_stiffness.x.array[:] = 0.0
        for sup in self.scene.supports:
            if sup.kind == "pivot":
                self._at_vertex(self.pivot_stiffness, sup.beam, sup.at, sup.stiffness)

    def add_energy(self, term: ufl.Form) -> None:
        """Add an energy term (a UFL form of the groups' ``u``, ``q``, ``r``) before solving."""
        self._extra_energy.append(term)

    def _coupling(self) -> set[tuple[int, int]]:
        """Non-zero Jacobian blocks (row, column) of the built-in forms."""
        G = len(self.groups)
        pairs = {(i, i) for i in range(G + len(self.multipliers))}
        for site in self.beam_mesh.joints:
            j = self.scene.joints[site.joint]
            a = self.beam_mesh.beam_group[self._index[j.parent]]
            b = self.beam_mesh.beam_group[self._index[j.child]]
            lam = G + site.slot
            pairs |= {(a, b), (b, a), (a, lam), (lam, a), (b, lam), (lam, b)}
        return pairs

    @property
    def entity_maps(self) -> list[dolfinx.mesh.EntityMap]:
        """Entity maps of the groups' and the slots' submeshes to the parent."""
        maps = [g.group.entity_map for g in self.groups if g.group.entity_map is not None]
        return maps + [pmap for _, pmap in self.beam_mesh.slot_meshes]

    def end_state(
        self, beam: str, at: str
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Current position (3,) and frame (3, 3), columns d1, d2, d3, at a beam end.

        Collective: the rank owning the end vertex computes, all ranks receive.
        """
        b = self._index[beam]
        v = self.beam_mesh.owned_vertex(b, at)
        data = np.zeros(12)
        if v is not None:
            r, _, frame = self._node_state(b, v)
            data = np.concatenate([r, frame.ravel()])
        data = self.beam_mesh.comm.allreduce(data, op=MPI.SUM)
        return data[:3], data[3:12].reshape(3, 3)

    def _supported_vertices(self, group: Group) -> dict[str, list[int] | None]:
        """The vertices of ``group``'s submesh on this rank held by each kind of support.

        ``None``: the group has no support of that kind (known on every rank, which then
        makes the same conditions); a rank may hold none of the vertices of one.
        """
        bm = self.beam_mesh
        held: dict[str, list[int] | None] = {"clamp": None, "pivot": None}
        for s in self.scene.supports:
            b = self._index[s.beam]
            if bm.beam_group[b] != group.index:
                continue
            v = bm.end_vertices.get((b, s.at))
            vertices = [int(group.vertex_to_sub[v])] if v is not None else []
            held[s.kind] = (held[s.kind] or []) + vertices
        return held

    def _multiplier_space(self, slot: int, c: int) -> dolfinx.fem.FunctionSpace:
        """Component ``c`` of the slot's multiplier space, made once.

        Each end stop touched or released makes its conditions again, and each subspace
        makes a dofmap view and UFL's checks.
        """
        cache = self.__dict__.setdefault("_multiplier_spaces", {})
        if (slot, c) not in cache:
            cache[(slot, c)] = self.multipliers[slot].function_space.sub(c)
        return cache[(slot, c)]

    def _slot_cells(self, slot: int) -> dict[int, int]:
        """Local parent vertex -> cell of the point submesh of ``slot`` (computed once)."""
        cache = self.__dict__.setdefault("_slot_cell_maps", {})
        if slot in cache:
            return cache[slot]
        point_mesh, pmap = self.beam_mesh.slot_meshes[slot]
        ncells = point_mesh.topology.index_map(0)
        vertices = pmap.sub_topology_to_topology(
            np.arange(ncells.size_local + ncells.num_ghosts, dtype=np.int32), inverse=False
        )
        cache[slot] = {int(v): c for c, v in enumerate(vertices)}
        return cache[slot]


class BeamProblem(ChainProblem):
    """Spaces, fields and forms of a scene; the UFL objects are public for extension.

    Attributes:
        scene: the description solved.
        beam_mesh: parent mesh, groups and joint sites.
        groups: unknowns and kinematics of each beam group.
        multipliers: joint multipliers, one DG0 (6,) function per slot (empty without joints).
        load_factor: :class:`dolfinx.fem.Constant` scaling every load, 0 to 1.
        tau, jac: chord direction and ds/dx (DG0 on the parent mesh).
        energy: total potential of the conservative parts (UFL form, a number).
        virtual_work: virtual work of the moments, per unknown block (UFL forms or None).
        bcs: Dirichlet conditions (supports, inactive joint multipliers); a list that may
            change between solves (end stops), never re-created.
    """

    def __init__(self, scene: Scene, comm: MPI.Comm = MPI.COMM_WORLD):
        """Build the discretisation of ``scene`` on ``comm`` (collective)."""
        self.scene = scene
        pivot_axes = _pivot_axes(scene)  # checks first: before any collective call
        check_scene(scene)
        self._index = {b.name: i for i, b in enumerate(scene.beams)}
        self.beam_mesh: BeamMesh = create_beam_mesh(scene, comm)
        msh = self.beam_mesh.mesh
        self.tau, self.jac = chord_fields(self.beam_mesh)
        self.load_factor = dolfinx.fem.Constant(msh, 0.0)
        self._zero = dolfinx.fem.Constant(msh, 0.0)
        self._define_data(pivot_axes)
        self._define_measures()
        self._define_unknowns_and_forms()

    def _structure(self) -> tuple[Any, ...]:
        """Whether a beam has a pivot axis (``B`` in the kinematics); the spring laws present."""
        present = {name for j in self.scene.joints for name in KINDS[j.kind].springs(j)}
        return self._has_pivot_axes, tuple(sorted(present))

    def _form_data(self) -> dict[str, Any]:
        return {
            "C_N": self.C_N, "C_M": self.C_M, "f": self.f, "B": self.B,
            "point_force": self.point_force, "dead_moment": self.dead_moment,
            "follower_moment": self.follower_moment, "pivot_stiffness": self.pivot_stiffness,
        }  # fmt: skip

    # -- set-up ---------------------------------------------------------------------------
    def _define_data(self, pivot_axes: dict[int, npt.NDArray[np.float64]]) -> None:
        """Cellwise section data and loads, and vertex-valued point loads (all Functions)."""
        msh, bm = self.beam_mesh.mesh, self.beam_mesh
        beams = self.scene.beams
        DG0v = bm.space(msh, ("DG", 0, (3,)))
        self.C_N = dolfinx.fem.Function(DG0v, name="C_N")
        self.C_M = dolfinx.fem.Function(DG0v, name="C_M")
        self.f = dolfinx.fem.Function(DG0v, name="force_per_length")
        self.B = dolfinx.fem.Function(bm.space(msh, ("DG", 0, (3, 3))), name="B")
        self._assign_sections()
        bases = np.array([orthonormal_basis(pivot_axes.get(i)) for i in range(len(beams))])
        self._has_pivot_axes = bool(pivot_axes)
        cellwise(self.B, bases[bm.cell_beam])

        P1v = bm.space(msh, ("Lagrange", 1, (3,)))
        self.point_force = dolfinx.fem.Function(P1v, name="point_force")
        self.dead_moment = dolfinx.fem.Function(P1v, name="dead_moment")
        self.follower_moment = dolfinx.fem.Function(P1v, name="follower_moment")
        self.pivot_stiffness = dolfinx.fem.Function(
            bm.space(msh, ("Lagrange", 1)), name="pivot_stiffness"
        )
        self._joint_end_map = self._joint_ends()
        self._terms = self.load_terms(self.scene)
        self._assign_loads()
        self._assign_pivot_springs()

    def _assign_sections(self) -> None:
        bm, beams = self.beam_mesh, self.scene.beams
        cellwise(self.C_N, np.array([b.section.force_stiffness() for b in beams])[bm.cell_beam])
        cellwise(self.C_M, np.array([b.section.moment_stiffness() for b in beams])[bm.cell_beam])

    def _assign_springs(self) -> None:
        def springs(site: Any) -> list[float]:
            joint = self.scene.joints[site.joint]
            values = KINDS[joint.kind].springs(joint)
            return [values.get(name, 0.0) for name in SPRINGS]

        self._write_sites("springs", springs)

    def _terms_of(self, load: Load) -> set[str]:
        at_joint = (load.beam, load.at) in self._joint_end_map  # in the joint's integral
        terms = {"joint loads"} if at_joint else {"force"} if any(load.force) else set()
        if any(load.moment):
            terms.add(
                f"joint {load.moment_type} moment" if at_joint else f"{load.moment_type} moment"
            )
        return terms

    def _load_functions(self) -> list[dolfinx.fem.Function]:
        slots = [d["loads"] for d in getattr(self, "_slot_data", [])]
        return [self.f, self.point_force, self.dead_moment, self.follower_moment, *slots]

    def _assign_loads(self) -> None:
        """Distributed forces, point loads at free ends, and at joints (``_joint_loads``)."""
        bm = self.beam_mesh
        cellwise(self.f, np.array([b.force_per_length for b in self.scene.beams])[bm.cell_beam])
        joint_ends = self._joint_end_map
        self._joint_loads = {}
        for load in self.scene.loads:
            values = np.zeros(9)
            values[:3] = load.force
            m = 3 if load.moment_type == "dead" else 6
            values[m : m + 3] = load.moment
            key = (load.beam, load.at)
            if key in joint_ends:  # applied in that joint's integral, on the beam's side
                j, side = joint_ends[key]
                store = self._joint_loads.setdefault(j, np.zeros(18))
                store[9 * side : 9 * side + 9] += values
                continue
            self._at_vertex(self.point_force, load.beam, load.at, values[:3])
            self._at_vertex(self.dead_moment, load.beam, load.at, values[3:6])
            self._at_vertex(self.follower_moment, load.beam, load.at, values[6:9])

    def _define_group(self, group: Group) -> BeamGroup:
        """Space, unknowns and kinematics of one group: MODEL.md eqs. (2)-(4) and (6)."""
        degree = self.scene.solver.degree
        # One blocked element of 8 components per node, (u, q, mu) = (0:3, 3:7, 7): the
        # matrices get block size 8 (blocked insertion is several times faster than a
        # mixed element's scalar one).
        W = self.beam_mesh.space(group.mesh, lagrange_element(degree, (8,)))
        w = dolfinx.fem.Function(W, name=f"unknowns_{group.index}")
        w.x.array.reshape(-1, 8)[:, 3] = 1.0  # identity rotation
        ref = ReferenceFields.create(self.beam_mesh, group, degree)
        return BeamGroup(
            group=group, W=W, w=w, reference=ref, dx=self._dx(group.index),
            kinematics=lambda: self._group_kinematics(W, w, ref),
        )  # fmt: skip

    def _group_kinematics(
        self, W: dolfinx.fem.FunctionSpace, w: dolfinx.fem.Function, ref: ReferenceFields
    ) -> dict[str, Any]:
        """The UFL attributes of a group's :class:`BeamGroup` (made when first read)."""
        u, q_local, mu = _split(w)
        Lambda0 = kin.rotation_matrix(ref.q0)
        q, r, R, Gamma, K = self._kinematics(ref, Lambda0, w)
        N = ufl.as_vector([self.C_N[i] * Gamma[i] for i in range(3)])
        M = ufl.as_vector([self.C_M[i] * K[i] for i in range(3)])

        def derived() -> dict[str, ufl.core.expr.Expr]:
            Lambda = R * Lambda0
            return {"Lambda": Lambda, "n": Lambda * N, "m": Lambda * M}

        v = ufl.TestFunction(W)
        _, dq_local, _ = _split(v)
        dq = self._global(dq_local)

        def pairs(Gamma: Any, K: Any) -> list[tuple[ufl.core.expr.Expr, ufl.core.expr.Expr]]:
            return [(self.C_N[i], Gamma[i]) for i in range(3)] + [
                (self.C_M[i], K[i]) for i in range(3)
            ]

        own = pairs(Gamma, K)

        def strains(x: ufl.core.expr.Expr) -> list[tuple[ufl.core.expr.Expr, ufl.core.expr.Expr]]:
            return own if x is w else pairs(*self._kinematics(ref, Lambda0, x)[3:])

        return {
            "u": u, "q_local": q_local, "q": q, "r": r, "mu": mu, "Gamma": Gamma, "K": K,
            "strain_energy_density": 0.5 * ufl.dot(Gamma, N) + 0.5 * ufl.dot(K, M),
            "test": v, "dq": dq, "strains": strains, "derived": derived,
        }  # fmt: skip

    def _global(self, q_local: ufl.core.expr.Expr) -> ufl.core.expr.Expr:
        """The quaternion (or its variation) of the unknowns' ``q_local``: vector part ``B q_v``.

        ``B`` is the identity where no beam has a pivot: the forms then leave it out.
        """
        if not self._has_pivot_axes:
            return q_local
        return ufl.as_vector([q_local[0], *(self.B * kin.vector_part(q_local))])

    def _kinematics(
        self, ref: ReferenceFields, Lambda0: ufl.core.expr.Expr, w: ufl.core.expr.Expr
    ) -> tuple[Any, ...]:
        """(q, r, R, Gamma, K) of an unknown ``w`` of a group's space (MODEL.md eqs. 3-4).

        Lambda = R(q) Lambda0 with Lambda0 = R(q0) data, so Gamma = Lambda0^T (R^T r' - r0')
        and K - K0 = Lambda0^T axial(R^T R'): the unknowns enter only through R(q) and its
        curvature, which keeps the forms small.
        """
        u, q_local, _ = _split(w)
        q = self._global(q_local)
        r = ref.r0 + u
        R = kin.rotation_matrix(q)
        Gamma = Lambda0.T * (R.T * self.d_ds(r) - self.d_ds(ref.r0))
        K = Lambda0.T * kin.material_curvature(q, self.d_ds(q))
        return q, r, R, Gamma, K

    def _define_joint_data(self) -> list[dolfinx.fem.Function]:
        """Per slot: the multipliers and the joints' frames, springs, offsets and loads."""
        bm = self.beam_mesh
        self._slot_data: list[dict[str, dolfinx.fem.Function]] = []
        multipliers = []
        for k, (point_mesh, _) in enumerate(bm.slot_meshes):
            shapes: dict[str, tuple[int, ...]] = {
                "hinge": (3, 3),
                "slide": (3, 3),
                "carried": (),
                "springs": (len(SPRINGS),),
                "offset": (3,),
                "loads": (18,),
                "multipliers": (6,),
            }
            data = self._slot_functions(point_mesh, k, shapes)
            multipliers.append(data.pop("multipliers"))
            cell_of_vertex = self._slot_cells(k)
            where = {  # (looked up once: a chain has thousands of joints)
                key: (f.x.array, f.function_space.dofmap.bs, f.function_space.dofmap.list[:, 0])
                for key, f in data.items()
            }
            for site in bm.joints:
                if site.slot != k or site.vertex < 0:
                    continue
                joint = self.scene.joints[site.joint]
                kind = KINDS[joint.kind]
                cell = cell_of_vertex[site.vertex]
                values: dict[str, Any] = {
                    "hinge": orthonormal_basis(kind.hinge_axis(joint)),
                    "slide": orthonormal_basis(kind.slide_axis(joint)),
                    "carried": float(kind.carried(joint)),
                    "springs": [kind.springs(joint).get(name, 0.0) for name in SPRINGS],
                    "loads": self._joint_loads.get(site.joint, np.zeros(18)),
                }
                for key, value in values.items():
                    array, bs, dofs = where[key]
                    dof = dofs[cell]
                    array[dof * bs : (dof + 1) * bs] = np.ravel(value)
            self._slot_data.append(data)
        return multipliers

    def _define_forms(self) -> None:
        """Energy (eq. 5, the dead loads, the joints), the gauge, the moments' work."""
        scene, lf, jac = self.scene, self.load_factor, self.jac
        energy: list[ufl.Form | None] = []
        gauge: list[ufl.Form | None] = []
        work: list[list[ufl.Form | None]] = [[] for _ in self.groups]

        terms = self._terms  # (a load case may change their values, not these)
        has_f = "force_per_length" in terms
        has_force = "force" in terms
        has_dead, has_follower = "dead moment" in terms, "follower moment" in terms
        has_pivot_spring = any(s.kind == "pivot" for s in scene.supports)
        self.strain_energy = [integrate(g.strain_energy_density * jac, g.dx) for g in self.groups]
        self._gauge_parts = []
        for i, g in enumerate(self.groups):
            dx, ds = g.dx, self._ds(g.group.index)
            condition = ufl.dot(g.q_local, g.q_local) - 1
            self._gauge_parts.append((g.mu, condition))
            gauge.append(integrate(g.mu * condition, self._dx_nodes(i)))
            if has_f:
                energy.append(integrate(-lf * ufl.dot(self.f, g.u) * jac, dx))
            if has_force:
                energy.append(integrate(-lf * ufl.dot(self.point_force, g.u), ds))
            if has_pivot_spring:
                phi = 2 * ufl.atan2(g.q_local[3], g.q_local[0])
                energy.append(integrate(0.5 * self.pivot_stiffness * phi**2, ds))
            if has_dead:
                spin = kin.spatial_spin(g.q, g.dq)
                work[i].append(integrate(lf * ufl.dot(self.dead_moment, spin), ds))
            if has_follower:
                spin = kin.material_spin(g.q, g.dq)
                work[i].append(integrate(lf * ufl.dot(self.follower_moment, spin), ds))
        if scene.joints:
            energy.append(self._joint_lagrangian(work))
        self.other_energy = sum_forms(energy)
        total = sum_forms([*self.strain_energy, self.other_energy])
        assert total is not None
        self.energy = total
        self.gauge = sum_forms(gauge)
        self.virtual_work = [sum_forms(w) for w in work] + [None] * len(self.multipliers)

    def _joint_lagrangian(self, work: list[list[ufl.Form | None]]) -> ufl.Form:
        """Constraints lambda . g, springs Q and joint-vertex loads, MODEL.md eqs. (12)-(37)."""
        scene, lf = self.scene, self.load_factor
        # every spring law of the kinds present, even at zero stiffness: the soft-joint
        # homotopy of the solver stiffens them temporarily without recompiling
        present = {name for j in scene.joints for name in KINDS[j.kind].springs(j)}
        has_loads = "joint loads" in self._terms
        # the moments' work only where there are moments (it makes the matrix unsymmetric)
        has_dead = "joint dead moment" in self._terms
        has_follower = "joint follower moment" in self._terms
        total: list[ufl.Form | None] = []
        for i, slot, a, b in self._joints_integrated:
            gp, gc = self.groups[a], self.groups[b]
            data = {key: f("+") for key, f in self._slot_data[slot].items()}
            lam = self.multipliers[slot]("+")
            qp, qc = gp.q("+"), gc.q("-")
            S0 = data["slide"]
            S = data["carried"] * kin.rotation_matrix(qp) * S0 + (1 - data["carried"]) * S0
            terms = JointTerms(
                gap=gc.r("-") - gp.r("+"),
                slide_frame=S,
                relative=kin.multiply(kin.conjugate(qp), qc),
                hinge_frame=data["hinge"],
            )
            g_r = S.T * terms.gap - data["offset"]
            g_t = data["hinge"].T * kin.vector_part(terms.relative)
            density = ufl.dot(ufl.as_vector([lam[k] for k in range(3)]), g_r) + ufl.dot(
                ufl.as_vector([lam[k] for k in range(3, 6)]), g_t
            )
            # Zero, but gives the multiplier block its diagonal (for the inactive ones' rows).
            density += 0.5 * self._zero * ufl.dot(lam, lam)
            for k, name in enumerate(SPRINGS):
                if name in present:
                    density += data["springs"][k] * SPRINGS[name](terms)
            if has_loads:
                L = data["loads"]
                F_p = ufl.as_vector([L[k] for k in range(3)])
                F_c = ufl.as_vector([L[k] for k in range(9, 12)])
                density -= lf * (ufl.dot(F_p, gp.u("+")) + ufl.dot(F_c, gc.u("-")))
                for side, (g, rst) in enumerate(((gp, "+"), (gc, "-"))):
                    moments: Any = 0
                    if has_dead:
                        Md = ufl.as_vector([L[9 * side + k] for k in range(3, 6)])
                        moments += ufl.dot(Md, kin.spatial_spin(g.q(rst), g.dq(rst)))
                    if has_follower:
                        Mf = ufl.as_vector([L[9 * side + k] for k in range(6, 9)])
                        moments += ufl.dot(Mf, kin.material_spin(g.q(rst), g.dq(rst)))
                    if has_dead or has_follower:
                        work[a if side == 0 else b].append(integrate(lf * moments, self._dS(i)))
            total.append(integrate(density, self._dS(i)))
        joints = sum_forms(total)
        assert joints is not None
        return joints

    def _define_supports(self) -> list[dolfinx.fem.DirichletBC]:
        """Clamp (eq. 8): u = 0, q = 1, mu = 0. Pivot (eq. 9): u = 0, q1 = q2 = 0 in ``B``."""
        bcs = []
        for g in self.groups:
            held = self._supported_vertices(g.group)
            if (clamped := held["clamp"]) is not None:  # every unknown: one condition
                bcs.append(_node_condition(g.W, clamped, _CLAMPED))
            if (pivoted := held["pivot"]) is not None:  # u and q1, q2 (in B): 0
                for c in [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2)]:
                    V = g.W.sub(_COMPONENT[c])
                    dofs = dolfinx.fem.locate_dofs_topological(V, 0, np.array(pivoted, np.int32))
                    bcs.append(dolfinx.fem.dirichletbc(np.float64(0.0), dofs, V))
        return bcs

    def _multiplier_dofs(
        self, slot: int, component: int, joints: list[int]
    ) -> npt.NDArray[np.int32]:
        """Dofs of one multiplier component of ``joints`` (collective)."""
        cell_of_vertex = self._slot_cells(slot)
        sites = self.beam_mesh.joints
        cells = [cell_of_vertex[sites[j].vertex] for j in joints if sites[j].vertex >= 0]
        V = self._multiplier_space(slot, component)
        return dolfinx.fem.locate_dofs_topological(V, 0, np.array(cells, dtype=np.int32))

    def _inactive_multiplier_bc(self, slot: int, c: int) -> dolfinx.fem.DirichletBC:
        """Multiplier component ``c`` held at zero where a joint lacks that constraint.

        A kind's constraints are fixed, but the slide constraint of a joint with end stops is
        on only while the stop is touched (``self.stops``). Collective.
        """
        inactive = []
        for site in self.beam_mesh.joints:
            kind = KINDS[self.scene.joints[site.joint].kind]
            active = (kind.position + kind.rotation)[c] or (c == 2 and site.joint in self.stops)
            if site.slot == slot and not active:
                inactive.append(site.joint)
        dofs = self._multiplier_dofs(slot, c, inactive)
        space = self._multiplier_space(slot, c)
        return dolfinx.fem.dirichletbc(np.float64(0.0), dofs, space)

    def set_stop(self, joint: int, offset: float | None) -> None:
        """Touch an end stop (slide held at ``offset``) or release it (``None``). Collective.

        MODEL.md eq. (33): the slide of a prismatic or cylindrical joint is bounded.
        """
        site = self.beam_mesh.joints[joint]
        if offset is None:
            self.stops.pop(joint, None)
        else:
            self.stops[joint] = offset
        if site.vertex >= 0:
            f = self._slot_data[site.slot]["offset"]
            cell = self._slot_cell(site.slot, site.vertex)
            f.x.array[3 * f.function_space.dofmap.list[cell, 0] + 2] = offset or 0.0
            lam = self.multipliers[site.slot]
            if offset is None:  # a released stop carries no force
                lam.x.array[6 * lam.function_space.dofmap.list[cell, 0] + 2] = 0.0
        i = self._multiplier_bc_index[(site.slot, 2)]
        self.bcs[i] = self._inactive_multiplier_bc(site.slot, 2)  # in place: SNES holds the list

    # -- soft joints ------------------------------------------------------------------------

    def stiffen_rotations(self, extra: float) -> None:
        """Add ``extra`` (moment per radian) to every rotational joint spring and pivot.

        For continuation from stiff to the real soft joints (``extra = 0`` restores them).
        """
        if not hasattr(self, "_springs0"):
            self._springs0 = [d["springs"].x.array.copy() for d in self._slot_data]
            self._pivot0 = self.pivot_stiffness.x.array.copy()
            self._pivot_mask = np.zeros_like(self._pivot0)
            for sup in self.scene.supports:
                if sup.kind == "pivot":
                    v = self.beam_mesh.end_vertices.get((self._index[sup.beam], sup.at))
                    if v is not None:
                        self._pivot_mask[_vertex_dofs(self.pivot_stiffness.function_space, v)] = 1
        names = list(SPRINGS)
        for data, base in zip(self._slot_data, self._springs0, strict=True):
            values = base.copy().reshape(-1, len(names))
            for site in self.beam_mesh.joints:
                if site.vertex < 0 or data is not self._slot_data[site.slot]:
                    continue
                joint = self.scene.joints[site.joint]
                dof = data["springs"].function_space.dofmap.list[
                    self._slot_cell(site.slot, site.vertex), 0
                ]
                for n in KINDS[joint.kind].springs(joint):
                    if n in self._ROTATIONAL:
                        values[dof, names.index(n)] += extra
            data["springs"].x.array[:] = values.ravel()
        self.pivot_stiffness.x.array[:] = self._pivot0 + extra * self._pivot_mask

    # -- the public forms -------------------------------------------------------------------

    @property
    def node_layout(self) -> tuple[int, slice, slice]:
        """Components per node of a group's unknown, and which are displacement, rotation.

        ``(8, 0:3, 3:7)``: u, the quaternion q, the gauge multiplier.
        """
        return 8, slice(0, 3), slice(3, 7)

    def reference_unknowns(self) -> list[npt.NDArray[np.float64]]:
        """Arrays of every unknown in the reference configuration (no multipliers)."""
        arrays = [np.zeros_like(f.x.array) for f in self.unknowns]
        for a in arrays[: len(self.groups)]:
            a.reshape(-1, 8)[:, 3] = 1.0  # identity rotations
        return arrays

    def active_constraints(self) -> int:
        """Number of active equality constraints (collective: global sizes).

        The gauge multiplier of every node except the clamped ones (a clamp fixes the
        node's rotation and holds its multiplier at zero), each joint's kept constraints,
        and the slide of a joint resting on an end stop.
        """
        nodes = sum(g.W.dofmap.index_map.size_global for g in self.groups)
        clamps = sum(1 for s in self.scene.supports if s.kind == "clamp")
        joints = 0
        for i, joint in enumerate(self.scene.joints):
            kept = KINDS[joint.kind].position + KINDS[joint.kind].rotation
            joints += sum(kept) + (1 if i in self.stops and not kept[2] else 0)
        return nodes - clamps + joints

    # -- reading results ---------------------------------------------------------------------
    def _node_state(self, beam: int, vertex: int) -> tuple[npt.NDArray[np.float64], ...]:
        """Position, spatial rotation quaternion q and frame at a local parent vertex."""
        g = self.groups[self.beam_mesh.beam_group[beam]]
        v = int(g.group.vertex_to_sub[vertex])
        x = g.w.x.array
        node = x.reshape(-1, 8)[_vertex_dofs(g.W, v)[0]]
        u, ql = node[:3], node[3:7]
        d = _vertex_dofs(g.reference.r0.function_space, v)[0]
        r0 = g.reference.r0.x.array.reshape(-1, 3)[d]
        q0 = g.reference.q0.x.array.reshape(-1, 4)[d]
        v2c = self.beam_mesh.mesh.topology.connectivity(0, 1)
        cell = next(c for c in v2c.links(vertex) if self.beam_mesh.cell_beam[c] == beam)
        B = self.B.x.array.reshape(-1, 3, 3)[self.B.function_space.dofmap.list[cell, 0]]
        q = np.concatenate([[ql[0]], B @ ql[1:]])
        frame = quaternion_to_matrix(q[None])[0] @ quaternion_to_matrix(q0[None])[0]
        return r0 + u, q, frame

    def joint_state(self, name: str) -> JointState:
        """Angle, slide, transmitted force and moment of a joint (collective)."""
        names = [j.name for j in self.scene.joints]
        if name not in names:
            raise KeyError(f"no joint named {name!r}")
        i = names.index(name)
        site = self.beam_mesh.joints[i]
        joint = self.scene.joints[i]
        data = np.zeros(2 + 3 * 4 + 6)
        if site.owned:
            data = self._local_joint_state(i)
        data = self.beam_mesh.comm.allreduce(data, op=MPI.SUM)
        kind = KINDS[joint.kind]
        mask = np.array(kind.position + kind.rotation, dtype=float)
        if i in self.stops:
            mask[2] = 1.0
        return JointState(
            angle=float(data[0]), slide=float(data[1]), force=data[2:5], moment=data[5:8],
            position_gap=data[8:11] * mask[:3], rotation_gap=data[11:14] * mask[3:],
            multipliers=data[14:20],
        )  # fmt: skip

    def _local_joint_state(self, i: int) -> npt.NDArray[np.float64]:
        """The joint's numbers on the rank owning its vertex, from nodal values."""
        joint, site = self.scene.joints[i], self.beam_mesh.joints[i]
        kind = KINDS[joint.kind]
        rp, qp, _ = self._node_state(self._index[joint.parent], site.vertex)
        rc, qc, _ = self._node_state(self._index[joint.child], site.vertex)
        Rp = quaternion_to_matrix(qp[None])[0]
        hinge = orthonormal_basis(kind.hinge_axis(joint))
        S = orthonormal_basis(kind.slide_axis(joint))
        if kind.carried(joint):
            S = Rp @ S
        rel = _quaternion_product(_conjugate(qp), qc)
        s, v = rel[0], rel[1:]
        a = hinge[:, 2]
        angle = (
            2 * np.arctan2(a @ v, s)
            if kind.name != "spherical"
            else 2 * np.arctan2(np.linalg.norm(v), abs(s))
        )
        gap = rc - rp
        slide = float(S[:, 2] @ gap)
        lam = self._joint_multipliers(i)
        springs = kind.springs(joint)
        # n at the child's start: d(L)/d(r_c), L = lambda . g + springs
        force = S @ lam[:3] + springs.get("slide", 0.0) * slide * S[:, 2]
        # m at the child's start: d(L)/d(theta_c) with d(q_p^* q_c) = 1/2 (0, Rp^T dtheta) rel
        moment = (
            0.5
            * Rp
            @ sum(
                (lam[3 + k] * (s * hinge[:, k] + np.cross(v, hinge[:, k])) for k in range(3)),
                np.zeros(3),
            )
        )
        if "revolute_sine" in springs:
            moment += springs["revolute_sine"] * np.sin(angle) * (Rp @ a)
        if "revolute_linear" in springs:
            moment += springs["revolute_linear"] * angle * (Rp @ a)
        if "spherical" in springs and np.linalg.norm(v) > 0:
            moment += springs["spherical"] * np.sin(angle) * (Rp @ (v / np.linalg.norm(v)))
        g_r = S.T @ gap - np.array([0.0, 0.0, self.stops.get(i, 0.0)])
        g_t = hinge.T @ v
        return np.concatenate([[angle, slide], force, moment, g_r, g_t, lam])

    def _slot_cell(self, slot: int, vertex: int) -> int:
        """Cell of the point submesh of ``slot`` at a local parent vertex."""
        return self._slot_cells(slot)[vertex]

    def _joint_multipliers(self, i: int) -> npt.NDArray[np.float64]:
        site = self.beam_mesh.joints[i]
        cell = self._slot_cell(site.slot, site.vertex)
        lam = self.multipliers[site.slot]
        dof = lam.function_space.dofmap.list[cell, 0]
        return lam.x.array[6 * dof : 6 * dof + 6].copy()


def _conjugate(q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    return np.concatenate([[q[0]], -q[1:]])


def _quaternion_product(
    a: npt.NDArray[np.float64], b: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    return np.concatenate(
        [[a[0] * b[0] - a[1:] @ b[1:]], a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])]
    )
