# # A three-link arm under gravity: pivot, revolute joints, springs, and the rigid limit
#
# Three flexible aluminium tubes are joined end to end: the first (`upper`) on a pivot about
# $z$ at the origin, held by a rotational spring $k_0$; `fore` and `hand` on revolute joints
# about $z$ (the `elbow` and the `wrist`) with springs $k_1$, $k_2$ (linear law: moment
# $k_i\varphi_i$, energy $\tfrac12 k_i\varphi_i^2$). Each link carries its weight $f$ per
# unit length (`force_per_length`) and the hand a payload $P$ at its tip. The arm starts
# horizontal and droops.
#
# **Equilibrium of the moments.** The strain energy of the beams and the joint conditions
# are invariant under a rigid rotation, so a virtual rotation $\delta\omega\,e_z$ of the
# part of the arm beyond a joint (or of the whole arm about the pivot) changes only that
# joint's spring and the work of the loads beyond it. Stationarity then gives, exactly (the
# rotation is a member of the finite-element space, so it holds for the discrete solution
# to solver tolerance):
#
# $$ k_i\,\varphi_i = M_i = e_z\cdot\Big[\sum_{j \ge i}\int_{\text{link } j}(r - p_i)\times f\,ds
#     + (r_{tip} - p_i)\times P\Big], $$
#
# where $p_i$ is the current position of the pivot or joint $i$ and $\varphi_0$ the pivot's
# rotation. For $i = 0$ the left side is the base reaction moment. The integrals are over the
# *deformed* links; the demo evaluates them in UFL with the solver's own quadrature.
#
# **The rigid-link limit.** If the links do not bend, link $j$ is straight at the absolute
# angle $\theta_j = \varphi_0 + \dots + \varphi_j$, the joints sit at
# $p_{j+1} = p_j + l_j(\cos\theta_j, \sin\theta_j)$, each weight $f l_j$ acts at the link's
# midpoint, and the three spring laws $k_i\varphi_i = M_i(\varphi)$ are three equations for
# the three angles: a small Newton iteration solves them below. Stiffening the links (all
# stiffnesses times $s$) must approach this limit, with an error $O(1/s)$.
#
# **One problem, many cases.** The stiffened arms and a sweep of the payload are cases of
# the flexible arm's problem (`Solver.resolve`): other sections, other loads, nothing set
# up or compiled again. The payload sweep goes by continuation, each payload from the last
# one's equilibrium in one load step, and the moment balance above must hold at each.
#
# The scene is `meshes/three_link_arm.toml`; `fenicsbeam solve meshes/three_link_arm.toml`
# solves its flexible case from the command line.

# +
import dataclasses
from pathlib import Path

from mpi4py import MPI

import dolfinx.fem
import numpy as np
import ufl

import fenicsbeam  # first: orders MPI ahead of the compiled bindings
from fenicsbeam.geometry import cellwise
from fenicsbeam.io import plot_chain
from fenicsbeam.problem import BeamProblem
from fenicsbeam.scene import scaled
from fenicsbeam.solver import jit_options, set_up

comm = MPI.COMM_WORLD
here = Path(__file__).resolve().parent
scene = fenicsbeam.load_scene(here.parent / "meshes" / "three_link_arm.toml")
# The arm is planar: `solve` hands it to the planar formulation (3 unknowns per node, the 3D
# answers to round-off), whose groups expose the same 3D position r as the 3D problem's.
names = [b.name for b in scene.beams]  # upper, fore, hand: the arm from base to tip
joint_names = [j.name for j in scene.joints]  # elbow, wrist
springs = np.array([scene.supports[0].stiffness, *(j.stiffness for j in scene.joints)])
lengths = np.array([np.linalg.norm(np.subtract(b.end, b.start)) for b in scene.beams])
weights = np.array([b.force_per_length for b in scene.beams])  # f per link, (3, 3)
payload = np.array(scene.loads[0].force)
# -

# ## The FE solution and its moments
#
# `link_moments` assembles $Q_j = e_z\cdot\int_{\text{link } j} r\times f\,ds$ for each link
# with an indicator field $\chi_j$ and the links' weights $f$ as a cellwise 3D field (one
# form, compiled once, assembled three times); with
# $\int_{\text{link } j} f\,ds = f l_j$, the moment about $p_i$ is
# $Q_j - e_z\cdot(p_i \times f l_j)$.

# +
def link_moments(problem: BeamProblem) -> np.ndarray:
    """Q_j for every link (collective; the same on every rank)."""
    msh = problem.beam_mesh.mesh
    chi = dolfinx.fem.Function(dolfinx.fem.functionspace(msh, ("DG", 0)))
    f = dolfinx.fem.Function(dolfinx.fem.functionspace(msh, ("DG", 0, (3,))))
    cellwise(f, weights[problem.beam_mesh.cell_beam])
    integrand = sum(ufl.cross(g.r, f)[2] * chi * problem.jac * g.dx for g in problem.groups)
    form = dolfinx.fem.form(integrand, entity_maps=problem.entity_maps, jit_options=jit_options())
    Q = np.zeros(len(problem.scene.beams))
    for j in range(len(Q)):
        cellwise(chi, (problem.beam_mesh.cell_beam == j).astype(np.float64))
        Q[j] = comm.allreduce(dolfinx.fem.assemble_scalar(form), op=MPI.SUM)
    return Q


def arm_state(problem: BeamProblem, payload: np.ndarray = payload) -> dict[str, np.ndarray]:
    """Angles, spring moments and load moments of the base and the joints (collective)."""
    start, frame = problem.end_state(names[0], "start")
    pivots = [start] + [problem.end_state(n, "start")[0] for n in names[1:]]
    tip, _ = problem.end_state(names[-1], "end")
    joints = [problem.joint_state(n) for n in joint_names]
    d3 = frame[:, 2]  # tangent at the pivot: e_x turned by phi_0 about z
    phi = np.array([np.arctan2(d3[1], d3[0]), *(s.angle for s in joints)])
    Q = link_moments(problem)
    loads = np.array([
        sum(Q[j] - np.cross(pivots[i], weights[j] * lengths[j])[2] for j in range(i, 3))
        + np.cross(tip - pivots[i], payload)[2]
        for i in range(3)
    ])  # fmt: skip
    gaps = max(max(np.abs(s.position_gap).max(), np.abs(s.rotation_gap).max()) for s in joints)
    return {
        "phi": phi,
        "spring": springs * phi,
        "loads": loads,
        "joint_moment": np.array([0.0, *(s.moment[2] for s in joints)]),
        "gap": np.array(gaps),
        "tip": tip,
    }


solver = set_up(scene, comm)  # (a Solver: `solve` is set_up, then solver.solve())
problem = solver.problem
report = solver.solve()
flexible = arm_state(problem)
out = Path("output") / "three_link_arm.png"
out.parent.mkdir(exist_ok=True)
plot_chain(problem, out, title="Three-link arm under gravity and a 20 N payload")

# the payload up to twice the scene's, each from the last one's equilibrium in one step
one_step = dataclasses.replace(scene.solver, steps=1)
sweep = {}
for factor in (1.25, 1.5, 1.75, 2.0):
    load = dataclasses.replace(scene.loads[0], force=tuple(factor * payload))
    case = dataclasses.replace(scene, loads=(load,), solver=one_step)
    case_report = solver.resolve(case, start="current")
    assert case_report.converged, case_report.message
    sweep[factor] = (arm_state(problem, factor * payload), case_report.newton_iterations)

# the links stiffened, from the straight arm as a fresh solve would
stiff = {}
for factor in (1e3, 1e4):
    stiff_report = solver.resolve(scaled(scene, sections=factor))
    assert stiff_report.converged, stiff_report.message
    stiff[factor] = arm_state(problem)
# -

# ## The rigid-link closed form, by Newton's method

# +
def rigid_moments(phi: np.ndarray) -> np.ndarray:
    """M_i of the rigid arm at the relative angles ``phi`` (base, elbow, wrist)."""
    theta = np.cumsum(phi)
    ends = [np.zeros(2)]
    for length, t in zip(lengths, theta, strict=True):
        ends.append(ends[-1] + length * np.array([np.cos(t), np.sin(t)]))
    loads = [  # (link, point of application, force), in the x-y plane
        *((j, 0.5 * (ends[j] + ends[j + 1]), weights[j, :2] * lengths[j]) for j in range(3)),
        (2, ends[3], payload[:2]),
    ]
    return np.array([
        sum((x - ends[i])[0] * F[1] - (x - ends[i])[1] * F[0] for j, x, F in loads if j >= i)
        for i in range(3)
    ])  # fmt: skip


rigid = np.zeros(3)
for _ in range(50):
    residual = springs * rigid - rigid_moments(rigid)
    h = 1e-7  # central differences: the Jacobian to ~1e-9, enough for Newton
    jacobian = np.column_stack([
        (springs * (rigid + h * e) - rigid_moments(rigid + h * e)
         - springs * (rigid - h * e) + rigid_moments(rigid - h * e)) / (2 * h)
        for e in np.eye(3)
    ])  # fmt: skip
    step = np.linalg.solve(jacobian, -residual)
    rigid += step
    if np.abs(step).max() < 1e-15:
        break
assert np.abs(springs * rigid - rigid_moments(rigid)).max() < 1e-12

rows = ["pivot", *joint_names]
if comm.rank == 0:
    print(f"converged: {report.converged} in {len(report.steps)} load steps, "
          f"{report.newton_iterations} Newton iterations")
    print("tip of the hand:", np.array2string(flexible["tip"], precision=6))
    print(f"{'':>6} {'k phi (N m)':>14} {'moment of loads':>16} {'rel. diff':>9} "
          f"{'phi flexible':>13} {'phi, EI x 1e3':>13} {'phi, EI x 1e4':>13} {'phi rigid':>13}")
    for i, row in enumerate(rows):
        diff = abs(flexible["spring"][i] - flexible["loads"][i]) / abs(flexible["loads"][i])
        print(f"{row:>6} {flexible['spring'][i]:>14.9f} {flexible['loads'][i]:>16.9f} "
              f"{diff:>9.1e} {flexible['phi'][i]:>13.9f} {stiff[1e3]['phi'][i]:>13.9f} "
              f"{stiff[1e4]['phi'][i]:>13.9f} {rigid[i]:>13.9f}")
    print(f"joint conditions: max |gap| = {float(flexible['gap']):.1e}")
    print("timings (s):", {k: round(v, 3) for k, v in report.timings.items()})
    print(f"{'payload (N)':>11} {'tip x':>10} {'tip y':>10} {'Newton its':>10} "
          f"{'max rel. diff k phi - M':>23}")
    for factor, (state, its) in sweep.items():
        diff = np.abs(state["spring"] - state["loads"]).max() / np.abs(state["loads"]).max()
        print(f"{-factor * payload[1]:>11.1f} {state['tip'][0]:>10.6f} {state['tip'][1]:>10.6f} "
              f"{its:>10d} {diff:>23.1e}")
    print(f"picture: {out}")
# -

# ## Checks
#
# * The base reaction moment $k_0\varphi_0$ and the joints' spring moments equal the moments
#   of the weights and the payload beyond them, to $10^{-8}$ relative (the solver's
#   residual tolerance is $10^{-10}$ of the load); the joints report the same moment.
# * The joint conditions hold to $10^{-10}$. Both hold at every payload of the sweep too,
#   each solved in a few Newton iterations from the last one, and the tip sinks as the
#   payload grows.
# * The links bend (their angles differ from the rigid limit by about $2\times10^{-3}$ rad),
#   and stiffening them approaches the rigid closed form as $1/s$: tenfold stiffer links,
#   tenfold smaller error (a ratio between 7 and 13; measured 10.0), $1.6\times10^{-7}$ rad
#   at $s = 10^4$.

# +
assert report.converged
sweep_states = [state for state, _ in sweep.values()]
for state in (flexible, *stiff.values(), *sweep_states):
    assert np.all(np.abs(state["spring"] - state["loads"]) < 1e-8 * np.abs(state["loads"]))
    assert np.allclose(state["joint_moment"][1:], state["spring"][1:], rtol=1e-8, atol=0)
    assert state["gap"] < 1e-10
tips_y = [flexible["tip"][1], *(state["tip"][1] for state in sweep_states)]
assert np.all(np.diff(tips_y) < 0)  # a heavier payload, a lower hand
errors = {factor: np.abs(state["phi"] - rigid).max() for factor, state in stiff.items()}
assert np.abs(flexible["phi"] - rigid).max() > 1e-3  # the flexible links do bend
assert 7 < errors[1e3] / errors[1e4] < 13
assert errors[1e4] < 1e-6
# -
