"""The problem description: scene files turned into validated, frozen dataclasses.

A scene is plain data with the user's units (consistent, e.g. N, m or N, mm). Nothing here
imports DOLFINx or PETSc, so a scene is checked on every rank before any collective call.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NoReturn

from fenicsbeam.toml_lines import KeyPath, key_lines

if TYPE_CHECKING:
    from mpi4py import MPI

__all__ = [
    "CASE_KEYS",
    "CASE_OPTIONS",
    "Arc",
    "Beam",
    "Joint",
    "Load",
    "Scene",
    "SceneError",
    "Section",
    "SolverOptions",
    "Support",
    "check_geometry",
    "check_case",
    "check_scene",
    "load_scene",
    "parse_scene",
    "scaled",
]

Vector = tuple[float, float, float]


class SceneError(ValueError):
    """A scene that cannot be solved; the message names the key at fault."""


@dataclass(frozen=True)
class Section:
    """Section stiffnesses in the material frame (d1, d2, d3), MODEL.md eq. (5).

    Attributes:
        EA: axial stiffness (force).
        GA1: shear stiffness along d1 (force).
        GA2: shear stiffness along d2 (force).
        GJ: torsional stiffness (force x length^2).
        EI1: bending stiffness about d1 (force x length^2).
        EI2: bending stiffness about d2 (force x length^2).

    """

    EA: float
    GA1: float
    GA2: float
    GJ: float
    EI1: float
    EI2: float

    def force_stiffness(self) -> Vector:
        """Diagonal of C_N, conjugate to Gamma = (v1, v2, v3 - 1)."""
        return (self.GA1, self.GA2, self.EA)

    def moment_stiffness(self) -> Vector:
        """Diagonal of C_M, conjugate to K = (u1, u2, u3)."""
        return (self.EI1, self.EI2, self.GJ)


@dataclass(frozen=True)
class Arc:
    """A circular-arc reference centreline.

    Starts at the beam's ``start`` with unit tangent ``direction`` and turns by ``angle``
    degrees about ``axis`` (right-handed); the centre is ``start + radius * axis x direction``.
    """

    radius: float
    angle: float
    direction: Vector
    axis: Vector

    @property
    def length(self) -> float:
        """Arc length (length)."""
        return self.radius * math.radians(self.angle)


@dataclass(frozen=True)
class Beam:
    """One flexible beam: its reference centreline, section frame, stiffness and load.

    Exactly one of ``end`` (straight), ``arc`` or ``mesh`` (centreline from a file) is set.

    Attributes:
        name: unique name used by supports, loads and joints.
        elements: number of finite elements along the beam.
        start: reference position of the start (length), shape (3,).
        end: reference position of the end for a straight beam.
        arc: circular-arc reference geometry.
        mesh: path of a gmsh ``.msh`` or XDMF file with the centreline.
        normal: reference direction of the section axis d1 (projected orthogonal to the
            tangent); ``None`` chooses the global axis least aligned with the tangent.
        section: section stiffnesses.
        force_per_length: dead distributed force (force/length), shape (3,).

    """

    name: str
    elements: int
    start: Vector
    section: Section
    end: Vector | None = None
    arc: Arc | None = None
    mesh: Path | None = None
    normal: Vector | None = None
    force_per_length: Vector = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Support:
    """A support at one end of a beam, MODEL.md eqs. (8)-(9).

    Attributes:
        beam: name of the supported beam.
        at: ``"start"`` or ``"end"``.
        kind: ``"clamp"`` (position and frame fixed) or ``"pivot"`` (position fixed, free
            rotation about ``axis``).
        axis: pivot axis in global coordinates, shape (3,).
        stiffness: rotational spring of a pivot, moment per radian (linear law).

    """

    beam: str
    at: Literal["start", "end"]
    kind: Literal["clamp", "pivot"]
    axis: Vector | None = None
    stiffness: float = 0.0


@dataclass(frozen=True)
class Load:
    """Point loads at one end of a beam (dead force; dead or follower moment).

    Attributes:
        beam: name of the loaded beam.
        at: ``"start"`` or ``"end"``.
        force: dead force (force), shape (3,).
        moment: moment (force x length), shape (3,): a fixed spatial axis when
            ``moment_type == "dead"``, carried by the end frame when ``"follower"``.
        moment_type: ``"dead"`` or ``"follower"``.

    """

    beam: str
    at: Literal["start", "end"]
    force: Vector = (0.0, 0.0, 0.0)
    moment: Vector = (0.0, 0.0, 0.0)
    moment_type: Literal["dead", "follower"] = "dead"


@dataclass(frozen=True)
class Joint:
    """An articulation between the end of ``parent`` and the start of ``child``.

    MODEL.md eqs. (12)-(15) (revolute), (30)-(33) (prismatic), (35)-(37) (cylindrical); a
    rigid joint welds the two ends at any angle; a spherical joint is a ball joint.

    Attributes:
        name: unique name (default ``"<parent>-<child>"``).
        kind: ``"revolute" | "prismatic" | "cylindrical" | "rigid" | "spherical"``.
        parent: beam whose end is joined.
        child: beam whose start is joined (each beam is the child of at most one joint).
        axis: hinge or slide axis in the reference configuration (unit), shape (3,).
        stiffness: revolute, spherical: moment per radian; prismatic: force per length.
        law: ``"sine"`` (moment kappa sin(phi), energy kappa (1 - cos phi)) or ``"linear"``
            (moment kappa phi); revolute and cylindrical.
        rotational_stiffness: cylindrical: moment per radian.
        axial_stiffness: cylindrical: force per length.
        axis_frame: prismatic and cylindrical slide axis ``"parent"`` (carried by the
            parent's end frame, exact) or ``"global"`` (fixed in space, the report's first
            approximation).
        max_slide: end stops of a prismatic or cylindrical joint, ``|slide| <= max_slide``
            (``None``: no stops).
    """

    name: str
    kind: Literal["revolute", "prismatic", "cylindrical", "rigid", "spherical"]
    parent: str
    child: str
    axis: Vector | None = None
    stiffness: float = 0.0
    law: Literal["sine", "linear"] = "sine"
    rotational_stiffness: float = 0.0
    axial_stiffness: float = 0.0
    axis_frame: Literal["parent", "global"] = "parent"
    max_slide: float | None = None


@dataclass(frozen=True)
class SolverOptions:
    """Discretisation and nonlinear-solver settings.

    Attributes:
        degree: Lagrange degree of position and rotation (1, 2 or 3).
        steps: number of equal load increments (cut automatically on failure).
        max_iterations: Newton iterations per load step before the step is cut.
        max_cuts: how many times one load step may be halved.
        rtol: relative residual tolerance of the answer: the residual below ``rtol`` times
            the full load's residual in the reference configuration.
        step_rtol: under load control, the load steps before the last are solved to a
            residual of ``step_rtol`` times their load increment's (relative like ``rtol``)
            when nothing reads their states: no ``on_step`` callback (or one that reads
            only the step records, ``step_states=False``) and no ``stability``. Their
            state starts the next step, whose Newton solve removes the rest with its own
            iterations: the same answer in fewer iterations. So are the stages of a step's
            continuation from stiffened springs but its last. 0 solves every step and
            stage to ``rtol``, as are the steps that are read (a recorded load path).
        stol: relative Newton step tolerance (below the residual's round-off floor).
        linear_solver: LU of the Newton systems: ``"band"`` (block LU in the band of a
            single group's matrix, serial: :mod:`fenicsbeam.band`; the fastest on long P1
            beams), ``"petsc"`` (PETSc's own block LU of the same kind, RCM ordering, serial;
            the fastest on other single beams), ``"mumps"`` (any problem, parallel), or
            ``"auto"`` (for a single group of beams in serial the band's with P1 and at
            least ``fenicsbeam.band.BAND_NODES`` nodes, else PETSc's; MUMPS otherwise, and
            MUMPS whenever a block LU meets a zero pivot).
        path: ``"load"`` (load control: the load factor rises in ``steps`` increments) or
            ``"arclength"`` (Crisfield's cylindrical arc length: the load factor is an
            unknown, so limit points, snap-through and snap-back are passed; the first arc
            is the tangent displacement of one load increment, 1 / ``steps``).
        max_steps: arc-length steps allowed before the full load must be reached.
        formulation: ``"auto"`` (the planar problem of :mod:`fenicsbeam.planar` when the
            scene is planar and no ``stability`` is asked for, the 3D one otherwise: same
            answers), ``"3d"``, ``"planar"`` (the nodal angle, the quaternion interpolated
            from its half-angles: 3 unknowns per node, the 3D answers to round-off; an error
            names what is not planar), ``"planar-quaternion"`` (the quaternion about the
            normal and its gauge: 5 per node, the same answers) or ``"planar-angle"`` (the
            angle interpolated: 3 per node, the same limit as h -> 0, more accurate at equal
            elements).
        stability: after each converged step, count the negative eigenvalues of the
            stiffness restricted to the constraints (the inertia of an LDL^T factorisation);
            a change marks a limit or bifurcation point.
        tangent: the Newton matrix: ``"mip"`` (the mixed-integration-point tangent of
            Magisano, Leonetti & Garcea, CMAME 313, 2017: its geometric stiffness takes the
            stress resultants predicted linearly from the last iterate instead of those of
            the current strains; the same residual, so the same answers, in a fraction of the
            iterations on slender beams) or ``"exact"`` (the tangent of the residual). Arc
            length always takes the exact one (its step control reads the path's curvature
            from the iteration counts).

    """

    degree: int = 2
    steps: int = 10
    max_iterations: int = 25
    max_cuts: int = 8
    rtol: float = 1e-10
    step_rtol: float = 1e-2
    stol: float = 1e-12
    linear_solver: Literal["auto", "band", "petsc", "mumps"] = "auto"
    path: Literal["load", "arclength"] = "load"
    max_steps: int = 500
    stability: bool = False
    formulation: Literal["auto", "3d", "planar", "planar-quaternion", "planar-angle"] = "auto"
    tangent: Literal["mip", "exact"] = "mip"


@dataclass(frozen=True)
class Scene:
    """A validated scene: beams, supports, loads, joints and solver settings.

    Every connected component of beams (linked through joints) has at least one support;
    each beam is the child of at most one joint and the joints form no cycle, so the beams
    form trees rooted at beams that are no joint's child.

    Attributes:
        beams: the beams, in file order (names unique).
        supports: at most one per beam end.
        loads: point loads at beam ends.
        joints: articulations, each from a parent's end to a child's start (names unique).
        solver: discretisation and nonlinear-solver settings.
        source: name put at the start of error messages (usually the scene file).
        lines: line in the scene file of each table and key, by key path as in the TOML
            data (``("beam", 0)`` is the first ``[[beam]]``, ``("beam", 0, "EA")`` its
            ``EA``); empty for a scene that was not read from a file. Not compared.

    """

    beams: tuple[Beam, ...]
    supports: tuple[Support, ...] = ()
    loads: tuple[Load, ...] = ()
    joints: tuple[Joint, ...] = ()
    solver: SolverOptions = field(default_factory=SolverOptions)
    source: str = "<scene>"
    lines: Mapping[KeyPath, int] = field(default_factory=dict, compare=False, repr=False)

    def beam(self, name: str) -> Beam:
        """Return the beam called ``name``."""
        for b in self.beams:
            if b.name == name:
                return b
        raise SceneError(f"{self.source}: no beam named {name!r}")

    def locate(self, *path: str | int) -> str:
        """Where a table or key is: ``"scene.toml:14"``, or just the source if unknown.

        Args:
            path: a key path, e.g. ``("joint", 2)`` for the third ``[[joint]]`` (the
                order of :attr:`joints`) or ``("beam", 0, "normal")``; a key that is not
                in the file falls back to its table's line.
        """
        return _Where(self.source, "", (), self.lines).locate(*path)


# --------------------------------------------------------------------------------------------
# Parsing and validation
# --------------------------------------------------------------------------------------------

_ZERO: Vector = (0.0, 0.0, 0.0)
_TOL = 1e-9  # relative tolerance of the parallel / orthogonal / zero-length tests
_GAP = 1e-8  # joint ends meet when closer than this times the longer beam's length
_AXES = 1e-12  # two pivot axes of one beam agree when |cos| > 1 - _AXES
_MAX_ANGLE = 3600.0  # degrees (ten turns)
_ENDS: tuple[Literal["start", "end"], ...] = ("start", "end")
_KINDS: tuple[Literal["clamp", "pivot"], ...] = ("clamp", "pivot")
_MOMENT_TYPES: tuple[Literal["dead", "follower"], ...] = ("dead", "follower")
_TABLES = ("solver", "beam", "support", "load", "joint")
_JointKind = Literal["revolute", "prismatic", "cylindrical", "rigid", "spherical"]
_JOINT_KINDS: tuple[_JointKind, ...] = (
    "revolute",
    "prismatic",
    "cylindrical",
    "rigid",
    "spherical",
)
_LAWS: tuple[Literal["sine", "linear"], ...] = ("sine", "linear")
_AXIS_FRAMES: tuple[Literal["parent", "global"], ...] = ("parent", "global")
#: joint kind -> the kind-specific keys it allows (besides name, kind, parent, child)
_JOINT_KEYS: dict[str, tuple[str, ...]] = {
    "revolute": ("axis", "stiffness", "law"),
    "prismatic": ("axis", "stiffness", "axis_frame", "max_slide"),
    "cylindrical": (
        "axis",
        "law",
        "rotational_stiffness",
        "axial_stiffness",
        "axis_frame",
        "max_slide",
    ),
    "rigid": (),
    "spherical": ("stiffness",),
}
_JOINT_AXIS = ("revolute", "prismatic", "cylindrical")  # kinds that require an axis
_JOINT_OPTIONAL = tuple(dict.fromkeys(k for keys in _JOINT_KEYS.values() for k in keys))
_DIRECT = ("EA", "GA1", "GA2", "GJ", "EI1", "EI2")
_SHORTHANDS = {"GA": ("GA1", "GA2"), "EI": ("EI1", "EI2")}
_MATERIAL = ("E", "G", "nu", "shear_factor", "section")
_GEOMETRY = ("end", "arc", "mesh")
_BEAM_KEYS = ("start", *_GEOMETRY, "normal", "force_per_length", *_DIRECT, *_SHORTHANDS, *_MATERIAL)
#: shape -> (dimension keys, default shear factor)
_SHAPES: dict[str, tuple[tuple[str, ...], float]] = {
    "rectangle": (("width", "height"), 5 / 6),
    "circle": (("radius",), 9 / 10),
    "tube": (("outer_radius", "inner_radius"), 0.5),
}
#: integer solver option -> (minimum, maximum or None)
_SOLVER_INTS = {
    "degree": (1, 3),
    "steps": (1, None),
    "max_iterations": (1, None),
    "max_cuts": (0, None),
    "max_steps": (1, None),
}
_SOLVER_FLOATS = ("rtol", "stol")
_TOML_TYPES = {bool: "boolean", int: "integer", float: "float", str: "string", list: "array"}


@dataclass(frozen=True)
class _Where:
    """A table of the scene, for error messages: ``<source>:<line>: <label>: <message>``.

    Attributes:
        source: the scene file (or the name given to :func:`parse_scene`).
        label: the table, e.g. ``[[beam]] 'arm'`` or ``[[beam]] 'arm' arc`` (empty: top level).
        path: its key path in the TOML data, e.g. ``("beam", 0, "arc")``.
        lines: key path -> line in the file (empty without a file).
    """

    source: str
    label: str = ""
    path: KeyPath = ()
    lines: Mapping[KeyPath, int] = field(default_factory=dict)

    def locate(self, *key: str | int) -> str:
        """``source:line`` of ``key`` in this table (else of the table), or ``source``."""
        full = (*self.path, *key)
        for n in range(len(full), max(len(self.path), 1) - 1, -1):
            line = self.lines.get(full[:n])
            if line is not None:
                return f"{self.source}:{line}"
        return self.source

    def fail(self, message: str, key: str | None = None) -> NoReturn:
        """Raise a SceneError at ``key`` (a name like ``"EA"`` or ``"start[1]"``) or the table."""
        where = self.locate(*_key_path(key)) if key is not None else self.locate()
        if self.label:
            where = f"{where}: {self.label}"
        raise SceneError(_one_line(f"{where}: {message}"))

    def sub(self, key: str) -> _Where:
        """The inline table ``key`` of this table."""
        return _Where(self.source, f"{self.label} {key}".strip(), (*self.path, key), self.lines)


def _key_path(key: str) -> KeyPath:
    """Key path of a key name in a message: ``"start[1]"`` -> ``("start", 1)``."""
    name, bracket, index = key.partition("[")
    return (name, int(index.rstrip("]"))) if bracket and index[:-1].isdigit() else (key,)


def _one_line(message: str) -> str:
    """Escape line breaks (a message is one line of standard error)."""
    return message.replace("\r", "\\r").replace("\n", "\\n")


def _type_name(value: Any) -> str:
    """Return the TOML name of the type of ``value``."""
    if isinstance(value, Mapping):
        return "table"
    return _TOML_TYPES.get(type(value), type(value).__name__)


def _names(keys: Iterable[str]) -> str:
    """Quoted, comma-separated key names."""
    return ", ".join(repr(k) for k in keys)


def _require(table: Mapping[str, Any], where: _Where, keys: Iterable[str]) -> None:
    """Reject a table that lacks any of ``keys`` (located at the table)."""
    missing = [k for k in keys if k not in table]
    if missing:
        s = "s" if len(missing) > 1 else ""
        where.fail(f"missing required key{s} {_names(missing)}")


def _check_keys(
    table: Mapping[str, Any],
    where: _Where,
    required: Sequence[str] = (),
    optional: Sequence[str] = (),
) -> None:
    """Reject keys that are not ``required`` or ``optional``, then missing ``required`` ones."""
    allowed = {*required, *optional}
    unknown = [k for k in table if k not in allowed]
    if unknown:
        s = "s" if len(unknown) > 1 else ""
        where.fail(
            f"unknown key{s} {_names(unknown)} (allowed: {', '.join(sorted(allowed))})",
            unknown[0],
        )
    _require(table, where, required)


def _table(value: Any, where: _Where, key: str) -> Mapping[str, Any]:
    """Check that ``value`` (of ``key``) is a (sub-)table."""
    if not isinstance(value, Mapping):
        where.fail(f"{key!r} must be a table, got {_type_name(value)}", key)
    return value


def _tables(data: Mapping[str, Any], key: str, where: _Where) -> list[Mapping[str, Any]]:
    """Return the entries of the array of tables ``[[key]]`` (empty if absent)."""
    value = data.get(key, [])
    if not isinstance(value, list | tuple) or not all(isinstance(t, Mapping) for t in value):
        where.fail(f"{key!r} must be an array of tables [[{key}]], got {_type_name(value)}", key)
    return list(value)


def _number(value: Any, where: _Where, key: str) -> float:
    """Check for a finite int or float (a bool is not a number); return it as float."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        where.fail(f"{key!r} must be a number, got {_type_name(value)}", key)
    try:
        number = float(value)
    except OverflowError:  # an int beyond the float range
        number = math.inf
    if not math.isfinite(number):
        where.fail(f"{key!r} must be finite, got {value}", key)
    return number


def _positive(value: Any, where: _Where, key: str, *, allow_zero: bool = False) -> float:
    """Check for a number > 0 (>= 0 with ``allow_zero``)."""
    number = _number(value, where, key)
    if number < 0 or (number == 0 and not allow_zero):
        where.fail(f"{key!r} must be {'>=' if allow_zero else '>'} 0, got {number:g}", key)
    return number


def _integer(value: Any, where: _Where, key: str, low: int, high: int | None = None) -> int:
    """Check for an integer in ``[low, high]``."""
    if isinstance(value, bool) or not isinstance(value, int):
        where.fail(f"{key!r} must be an integer, got {_type_name(value)}", key)
    if value < low or (high is not None and value > high):
        bounds = f">= {low}" if high is None else f"between {low} and {high}"
        where.fail(f"{key!r} must be {bounds}, got {value}", key)
    return value


def _string(value: Any, where: _Where, key: str) -> str:
    """Check for a non-empty string."""
    if not isinstance(value, str):
        where.fail(f"{key!r} must be a string, got {_type_name(value)}", key)
    if not value.strip():
        where.fail(f"{key!r} must not be empty", key)
    return value


def _name(value: Any, where: _Where) -> str:
    """Check a beam's or joint's ``name``: a non-empty string of printable characters."""
    name = _string(value, where, "name")
    if not name.isprintable():
        where.fail(f"'name' must be printable text (no line breaks or tabs), got {name!r}", "name")
    return name


def _choice[S: str](value: Any, where: _Where, key: str, choices: tuple[S, ...]) -> S:
    """Check for one of the strings ``choices``."""
    text = _string(value, where, key)
    for choice in choices:
        if text == choice:
            return choice
    where.fail(f"{key!r} must be one of {_names(choices)}, got {text!r}", key)


def _norm(v: Sequence[float]) -> float:
    """Return the Euclidean norm (no overflow before the result itself overflows)."""
    return math.hypot(*v)


def _cos(u: Sequence[float], v: Sequence[float]) -> float:
    """Return the cosine of the angle between two non-zero finite vectors."""
    nu, nv = _norm(u), _norm(v)
    return math.fsum((a / nu) * (b / nv) for a, b in zip(u, v, strict=True))


def _vector(
    value: Any, where: _Where, key: str, *, nonzero: bool = False, unit: bool = False
) -> Vector:
    """Check for a list of exactly 3 numbers; ``unit`` implies ``nonzero`` and normalises."""
    if not isinstance(value, list | tuple) or len(value) != 3:
        got = f"{len(value)} entries" if isinstance(value, list | tuple) else _type_name(value)
        where.fail(f"{key!r} must be a list of 3 numbers, got {got}", key)
    x, y, z = (_number(c, where, f"{key}[{i}]") for i, c in enumerate(value))
    length = _norm((x, y, z))
    if (nonzero or unit) and length == 0:
        where.fail(f"{key!r} must be non-zero", key)
    if unit and not math.isfinite(length):  # entries near the float range
        m = max(abs(x), abs(y), abs(z))
        x, y, z = x / m, y / m, z / m
        length = _norm((x, y, z))
    return (x / length, y / length, z / length) if unit else (x, y, z)


def _beam_name(value: Any, where: _Where, beams: Collection[str], key: str = "beam") -> str:
    """Check that ``value`` (the value of ``key``) names a defined beam."""
    name = _string(value, where, key)
    if name not in beams:
        where.fail(f"{key!r} {name!r} is not defined (beams: {_names(beams)})", key)
    return name


def _parse_solver(data: Mapping[str, Any], top: _Where) -> SolverOptions:
    """Parse the ``[solver]`` table."""
    table = _table(data.get("solver", {}), top, "solver")
    where = _Where(top.source, "[solver]", ("solver",), top.lines)
    _check_keys(
        table,
        where,
        optional=(
            *_SOLVER_INTS,
            *_SOLVER_FLOATS,
            "step_rtol",
            "linear_solver",
            "path",
            "stability",
            "formulation",
            "tangent",
        ),
    )
    options: dict[str, Any] = {
        key: _integer(table[key], where, key, low, high)
        for key, (low, high) in _SOLVER_INTS.items()
        if key in table
    }
    for key in _SOLVER_FLOATS:
        if key in table:
            options[key] = _positive(table[key], where, key)
    if "step_rtol" in table:
        options["step_rtol"] = _positive(table["step_rtol"], where, "step_rtol", allow_zero=True)
        if options["step_rtol"] >= 1:
            where.fail(f"'step_rtol' must be below 1, got {options['step_rtol']:g}", "step_rtol")
    if "linear_solver" in table:
        options["linear_solver"] = _choice(
            table["linear_solver"], where, "linear_solver", ("auto", "band", "petsc", "mumps")
        )
    if "path" in table:
        options["path"] = _choice(table["path"], where, "path", ("load", "arclength"))
    if "formulation" in table:
        options["formulation"] = _choice(
            table["formulation"], where, "formulation",
            ("auto", "3d", "planar", "planar-quaternion", "planar-angle"),
        )  # fmt: skip
    if "tangent" in table:
        options["tangent"] = _choice(table["tangent"], where, "tangent", ("mip", "exact"))
    if "stability" in table:
        if not isinstance(table["stability"], bool):
            value = table["stability"]
            where.fail(f"'stability' must be true or false, got {value!r}", "stability")
        options["stability"] = table["stability"]
    return SolverOptions(**options)


def _parse_arc(value: Any, beam: _Where) -> Arc:
    """Parse the inline table ``arc = {radius, angle, direction, axis}`` of a beam."""
    table = _table(value, beam, "arc")
    where = beam.sub("arc")
    _check_keys(table, where, required=("radius", "angle", "direction", "axis"))
    radius = _positive(table["radius"], where, "radius")
    angle = _positive(table["angle"], where, "angle")
    if angle > _MAX_ANGLE:
        where.fail(f"'angle' must be <= {_MAX_ANGLE:g} degrees, got {angle:g}", "angle")
    length = radius * math.radians(angle)
    if not (math.isfinite(length) and length > 0):
        where.fail(f"the arc length 'radius' x 'angle' = {length:g} is out of range", "radius")
    direction = _vector(table["direction"], where, "direction", unit=True)
    axis = _vector(table["axis"], where, "axis", unit=True)
    cos = abs(_cos(direction, axis))
    if cos > 1 - _TOL:
        where.fail("'direction' is parallel to 'axis'", "direction")
    if cos > _TOL:
        where.fail(f"'direction' must be orthogonal to 'axis' (cos = {cos:.3g})", "direction")
    return Arc(radius=radius, angle=angle, direction=direction, axis=axis)


def _resolve_mesh(value: Any, where: _Where, base_dir: Path | None) -> Path:
    """Find the mesh file in ``base_dir``, else in the current directory."""
    relative = Path(_string(value, where, "mesh"))
    folders = [Path.cwd()] if base_dir is None else [base_dir, Path.cwd()]
    for folder in folders:
        if (folder / relative).is_file():
            return (folder / relative).resolve()
    looked = ", ".join(dict.fromkeys(str(f.resolve()) for f in folders))
    where.fail(f"mesh file {str(relative)!r} not found (looked in {looked})", "mesh")


def _section_properties(shape: str, dims: Mapping[str, float]) -> tuple[float, float, float, float]:
    """Return area, second moments about d1 and d2, and torsion constant ``(A, I1, I2, J)``."""
    if shape == "rectangle":
        width, height = dims["width"], dims["height"]  # along d1, along d2
        a, b = max(width, height) / 2, min(width, height) / 2
        torsion = a * b**3 * (16 / 3 - 3.36 * (b / a) * (1 - b**4 / (12 * a**4)))  # Roark
        return width * height, width * height**3 / 12, height * width**3 / 12, torsion
    outer = dims["radius"] if shape == "circle" else dims["outer_radius"]
    inner = 0.0 if shape == "circle" else dims["inner_radius"]
    inertia = math.pi * (outer**4 - inner**4) / 4
    return math.pi * (outer**2 - inner**2), inertia, inertia, 2 * inertia


def _parse_stiffness(table: Mapping[str, Any], where: _Where) -> Section:
    """Parse a beam's stiffnesses, given directly or from a material and a section shape."""
    direct = [k for k in table if k in _DIRECT or k in _SHORTHANDS]
    material = [k for k in table if k in _MATERIAL]
    if direct and material:
        where.fail(
            f"mixes direct stiffnesses ({', '.join(direct)}) with material keys "
            f"({', '.join(material)}); give one or the other",
            material[0],
        )
    if not material:
        for shorthand, targets in _SHORTHANDS.items():
            clash = [k for k in targets if k in table]
            if shorthand in table and clash:
                where.fail(f"give {shorthand!r} or {_names(clash)}, not both", clash[0])
        values = {
            target: _positive(table[key], where, key)
            for key in direct
            for target in _SHORTHANDS.get(key, (key,))
        }
        missing = [k for k in _DIRECT if k not in values]
        if missing:
            where.fail(
                f"missing stiffness {_names(missing)} (give EA, GA1, GA2, GJ, EI1, EI2 with GA and "
                "EI as shorthands, or E, G or nu, and section)"
            )
        return Section(**values)

    _require(table, where, ("E", "section"))
    e_modulus = _positive(table["E"], where, "E")
    if ("G" in table) == ("nu" in table):
        where.fail("give exactly one of 'G' and 'nu'", "nu" if "nu" in table else None)
    if "G" in table:
        g_modulus = _positive(table["G"], where, "G")
    else:
        nu = _number(table["nu"], where, "nu")
        if not -1 < nu < 0.5:
            where.fail(f"'nu' must be in (-1, 0.5), got {nu:g}", "nu")
        g_modulus = e_modulus / (2 * (1 + nu))
    section = _table(table["section"], where, "section")
    swhere = where.sub("section")
    _require(section, swhere, ("shape",))
    shape = _choice(section["shape"], swhere, "shape", tuple(_SHAPES))
    keys, shear_factor = _SHAPES[shape]
    _check_keys(section, swhere, required=("shape", *keys))
    dims = {k: _positive(section[k], swhere, k, allow_zero=k == "inner_radius") for k in keys}
    if shape == "tube" and dims["inner_radius"] >= dims["outer_radius"]:
        swhere.fail("'inner_radius' must be < 'outer_radius'", "inner_radius")
    if "shear_factor" in table:
        shear_factor = _positive(table["shear_factor"], where, "shear_factor")
    area, inertia1, inertia2, torsion = _section_properties(shape, dims)
    shear = shear_factor * g_modulus * area
    values = {
        "EA": e_modulus * area,
        "GA1": shear,
        "GA2": shear,
        "GJ": g_modulus * torsion,
        "EI1": e_modulus * inertia1,
        "EI2": e_modulus * inertia2,
    }
    for key, value in values.items():  # products of finite numbers can overflow or vanish
        if not (math.isfinite(value) and value > 0):
            where.fail(f"'E' and 'section' give {key} = {value:g}: out of range", "section")
    return Section(**values)


def _parse_beam(table: Mapping[str, Any], where: _Where, base_dir: Path | None) -> Beam:
    """Parse one ``[[beam]]`` table."""
    _check_keys(table, where, required=("name", "elements"), optional=_BEAM_KEYS)
    name = _name(table["name"], where)
    elements = _integer(table["elements"], where, "elements", 1)
    start = _vector(table.get("start", _ZERO), where, "start")
    geometry = [k for k in _GEOMETRY if k in table]
    if len(geometry) != 1:
        where.fail(
            f"give exactly one of 'end', 'arc', 'mesh' (got {_names(geometry) or 'none'})",
            geometry[-1] if geometry else None,
        )
    normal = _vector(table["normal"], where, "normal", nonzero=True) if "normal" in table else None
    end = arc = mesh = None
    if "end" in table:
        end = _vector(table["end"], where, "end")
        tangent = [b - a for a, b in zip(start, end, strict=True)]
        length, size = _norm(tangent), max(_norm(start), _norm(end))
        if length == 0:
            where.fail("'end' equals 'start' (zero length)", "end")
        if not math.isfinite(length):
            where.fail(f"the length |'end' - 'start'| = {length:g} is out of range", "end")
        if length <= _TOL * size:
            where.fail(
                f"'end' is too close to 'start': the length {length:.3g} is below {_TOL:g} "
                f"of the coordinates ({size:.3g})",
                "end",
            )
        if normal is not None and abs(_cos(normal, tangent)) > 1 - _TOL:
            where.fail("'normal' is parallel to the beam", "normal")
    elif "arc" in table:
        arc = _parse_arc(table["arc"], where)
        if normal is not None and abs(_cos(normal, arc.direction)) > 1 - _TOL:
            where.fail("'normal' is parallel to the arc's start tangent 'direction'", "normal")
    else:
        mesh = _resolve_mesh(table["mesh"], where, base_dir)
    return Beam(
        name=name,
        elements=elements,
        start=start,
        section=_parse_stiffness(table, where),
        end=end,
        arc=arc,
        mesh=mesh,
        normal=normal,
        force_per_length=_vector(table.get("force_per_length", _ZERO), where, "force_per_length"),
    )


def _parse_support(table: Mapping[str, Any], where: _Where, beams: Collection[str]) -> Support:
    """Parse one ``[[support]]`` table."""
    _check_keys(table, where, required=("beam", "at", "kind"), optional=("axis", "stiffness"))
    beam = _beam_name(table["beam"], where, beams)
    at = _choice(table["at"], where, "at", _ENDS)
    kind = _choice(table["kind"], where, "kind", _KINDS)
    if kind == "clamp":
        for key in ("axis", "stiffness"):
            if key in table:
                where.fail(f"{key!r} is not allowed for a clamp (pivot only)", key)
        return Support(beam=beam, at=at, kind=kind)
    _require(table, where, ("axis",))
    return Support(
        beam=beam,
        at=at,
        kind=kind,
        axis=_vector(table["axis"], where, "axis", unit=True),
        stiffness=_positive(table.get("stiffness", 0.0), where, "stiffness", allow_zero=True),
    )


def _parse_load(table: Mapping[str, Any], where: _Where, beams: Collection[str]) -> Load:
    """Parse one ``[[load]]`` table."""
    _check_keys(table, where, required=("beam", "at"), optional=("force", "moment", "moment_type"))
    return Load(
        beam=_beam_name(table["beam"], where, beams),
        at=_choice(table["at"], where, "at", _ENDS),
        force=_vector(table.get("force", _ZERO), where, "force"),
        moment=_vector(table.get("moment", _ZERO), where, "moment"),
        moment_type=_choice(table.get("moment_type", "dead"), where, "moment_type", _MOMENT_TYPES),
    )


def _parse_joint(table: Mapping[str, Any], where: _Where, beams: Collection[str]) -> Joint:
    """Parse one ``[[joint]]`` table (the scene-level checks are in :func:`check_scene`)."""
    _check_keys(
        table, where, required=("kind", "parent", "child"), optional=("name", *_JOINT_OPTIONAL)
    )
    kind = _choice(table["kind"], where, "kind", _JOINT_KINDS)
    allowed = _JOINT_KEYS[kind]
    for key in _JOINT_OPTIONAL:
        if key in table and key not in allowed:
            kinds = ", ".join(k for k, keys in _JOINT_KEYS.items() if key in keys)
            hint = (
                "; use 'rotational_stiffness' and 'axial_stiffness'"
                if key == "stiffness" and kind == "cylindrical"
                else ""
            )
            where.fail(f"{key!r} is not allowed for a {kind} joint ({kinds} only{hint})", key)
    if kind in _JOINT_AXIS:
        _require(table, where, ("axis",))
    parent = _beam_name(table["parent"], where, beams, "parent")
    child = _beam_name(table["child"], where, beams, "child")
    if parent == child:
        where.fail(f"'parent' and 'child' are the same beam {parent!r}", "child")
    name = _name(table["name"], where) if "name" in table else f"{parent}-{child}"
    values: dict[str, Any] = {}
    if "axis" in table:
        values["axis"] = _vector(table["axis"], where, "axis", unit=True)
    for key in ("stiffness", "rotational_stiffness", "axial_stiffness"):
        if key in table:
            values[key] = _positive(table[key], where, key, allow_zero=True)
    if "law" in table:
        values["law"] = _choice(table["law"], where, "law", _LAWS)
    if "axis_frame" in table:
        values["axis_frame"] = _choice(table["axis_frame"], where, "axis_frame", _AXIS_FRAMES)
    if "max_slide" in table:
        values["max_slide"] = _positive(table["max_slide"], where, "max_slide")
    return Joint(name=name, kind=kind, parent=parent, child=child, **values)


def _at(scene: Scene, table: str, index: int, label: str = "") -> _Where:
    """The ``index``-th ``[[table]]`` of a parsed scene (tables keep their file order)."""
    return _Where(scene.source, label, (table, index), scene.lines)


def check_scene(scene: Scene) -> None:
    """Check the joint graph and the supports of a scene whose joints name distinct beams.

    Each beam is the child of at most one joint, the joints (parent -> child) form no cycle,
    every connected component of beams has a support, a pivot spring is not at a joint, and
    the pivots at both ends of one beam share their axis. Pure data: no file is read and
    nothing is collective, so every rank takes the same decision.

    Raises:
        SceneError: naming the beams, joints or supports at fault, at their table's line
            when the scene was read from a file.

    """
    parent_joint: dict[str, tuple[int, Joint]] = {}  # child beam -> the joint at its start
    for i, joint in enumerate(scene.joints):
        other = parent_joint.get(joint.child)
        if other is not None:
            _at(scene, "joint", i, f"[[joint]] {joint.name!r}").fail(
                f"beam {joint.child!r} is already the child of joint {other[1].name!r} "
                "(a beam's start can be joined to only one parent)",
                "child",
            )
        parent_joint[joint.child] = (i, joint)

    # With at most one parent per beam, a cycle is found by walking up from each beam.
    order = {b.name: i for i, b in enumerate(scene.beams)}
    done: set[str] = set()
    for beam in scene.beams:
        path: list[str] = []
        name: str | None = beam.name
        while name is not None and name not in done and name not in path:
            path.append(name)
            up = parent_joint.get(name)
            name = None if up is None else up[1].parent
        if name is not None and name in path:
            cycle = path[path.index(name) :][::-1]  # parent -> child order
            first = min(range(len(cycle)), key=lambda i: order[cycle[i]])
            cycle = cycle[first:] + cycle[:first]
            joints = [parent_joint[b] for b in cycle[1:] + cycle[:1]]
            last = max(i for i, _ in joints)  # the joint that closes the cycle in the file
            _at(scene, "joint", last).fail(
                f"joints form a cycle: {' -> '.join([*cycle, cycle[0]])} "
                f"(joints {_names(j.name for _, j in joints)})"
            )
        done.update(path)

    # Without cycles or shared children the joints link the beams into trees.
    neighbours: dict[str, list[str]] = {b.name: [] for b in scene.beams}
    for joint in scene.joints:
        neighbours[joint.parent].append(joint.child)
        neighbours[joint.child].append(joint.parent)
    supported = {s.beam for s in scene.supports}
    seen: set[str] = set()
    for beam in scene.beams:
        if beam.name in seen:
            continue
        component, stack = {beam.name}, [beam.name]
        while stack:
            for other_name in neighbours[stack.pop()]:
                if other_name not in component:
                    component.add(other_name)
                    stack.append(other_name)
        seen |= component
        if not component & supported:
            members = sorted(component, key=order.__getitem__)
            if len(members) == 1:
                message = f"beam {members[0]!r} has no support: it would move as a rigid body"
            else:
                message = (
                    f"beams {_names(members)} have no support: they would move as a rigid body"
                )
            _at(scene, "beam", order[members[0]]).fail(message)

    # Pivots the discretisation cannot represent (one rotation basis per beam).
    joint_ends = {(j.parent, "end") for j in scene.joints}
    joint_ends |= {(j.child, "start") for j in scene.joints}
    pivot_axis: dict[str, Vector] = {}
    for i, s in enumerate(scene.supports):
        if s.kind != "pivot" or s.axis is None:
            continue
        where = _at(scene, "support", i, f"[[support]] #{i + 1}")
        if s.stiffness > 0 and (s.beam, s.at) in joint_ends:
            where.fail(
                f"a pivot spring at the {s.at} of {s.beam!r}, which is a joint, is not supported "
                "(put the spring in the joint instead)",
                "stiffness",
            )
        other_axis = pivot_axis.setdefault(s.beam, s.axis)
        if abs(_cos(other_axis, s.axis)) < 1 - _AXES:
            where.fail(
                f"beam {s.beam!r} has pivots with different axes at both ends (not supported)",
                "axis",
            )


#: Solver options read at each solve, not at the set-up: another case may change them.
CASE_OPTIONS = ("steps", "max_iterations", "max_cuts", "rtol", "step_rtol", "stol", "max_steps")
#: What a case may change, by table: values the forms read as data, not structure.
CASE_KEYS = {
    "beam": ("force_per_length", "section"),
    "support": ("stiffness",),
    "joint": ("stiffness", "rotational_stiffness", "axial_stiffness", "max_slide"),
}


def check_case(old: Scene, new: Scene) -> None:
    """Check that ``new`` is a case of ``old``'s problem: other loads and stiffnesses.

    ``new`` may differ from ``old`` in its point loads (any number, at any beam end) and in
    the values of :data:`CASE_KEYS` (distributed forces, sections, spring stiffnesses, end
    stops) and of the solver options :data:`CASE_OPTIONS`. The geometry, the element
    counts, the kinds of supports and joints, their axes and spring laws, and the
    discretisation are ``old``'s. Which load terms the problem's forms have is checked by
    the problem (``ChainProblem.update``). Pure data, nothing collective.

    Raises:
        SceneError: naming the beam, support, joint, option or load at fault.

    """
    tables: tuple[tuple[str, Sequence[Any], Sequence[Any]], ...] = (
        ("beam", old.beams, new.beams),
        ("support", old.supports, new.supports),
        ("joint", old.joints, new.joints),
    )
    for table, first, second in tables:
        if len(first) != len(second):
            raise SceneError(
                f"{new.source}: {len(second)} [[{table}]] tables, the problem has "
                f"{len(first)}: another structure needs a new problem"
            )
        for i, (a, b) in enumerate(zip(first, second, strict=True)):
            keys = [k for k in _differences(a, b) if k not in CASE_KEYS[table]]
            if keys:
                label = f"[[{table}]] {b.name!r}" if table != "support" else f"[[support]] #{i + 1}"
                _at(new, table, i, label).fail(
                    f"{_names(keys)} {_differ(keys)} from the problem's: a case changes loads "
                    f"and the values of {_names(CASE_KEYS[table])} only (make a new problem "
                    "for another structure)",
                    keys[0],
                )
    keys = [k for k in _differences(old.solver, new.solver) if k not in CASE_OPTIONS]
    if keys:
        raise SceneError(
            f"{new.source}: [solver] {_names(keys)} {_differ(keys)} from the problem's: only "
            f"{_names(CASE_OPTIONS)} may change between cases"
        )
    beams = {b.name for b in new.beams}
    for i, ld in enumerate(new.loads):
        where = _at(new, "load", i, f"[[load]] #{i + 1}")
        if ld.beam not in beams:
            where.fail(f"no beam named {ld.beam!r}", "beam")
        if ld.at not in _ENDS:
            where.fail(f"'at' must be 'start' or 'end', got {ld.at!r}", "at")
        if ld.moment_type not in _MOMENT_TYPES:
            where.fail(f"moment_type must be 'dead' or 'follower', got {ld.moment_type!r}")
        for key in ("force", "moment"):
            _finite_vector(getattr(ld, key), where, key)
    for i, b in enumerate(new.beams):
        where = _at(new, "beam", i, f"[[beam]] {b.name!r}")
        _finite_vector(b.force_per_length, where, "force_per_length")
        for key in b.section.__dataclass_fields__:
            _positive(getattr(b.section, key), where, key)
    for i, sup in enumerate(new.supports):
        where = _at(new, "support", i, f"[[support]] #{i + 1}")
        _positive(sup.stiffness, where, "stiffness", allow_zero=True)
    for i, j in enumerate(new.joints):
        where = _at(new, "joint", i, f"[[joint]] {j.name!r}")
        for key in ("stiffness", "rotational_stiffness", "axial_stiffness"):
            _positive(getattr(j, key), where, key, allow_zero=True)
        if j.max_slide is not None:
            _positive(j.max_slide, where, "max_slide")
    check_scene(new)  # (a pivot spring at a joint)


def scaled(
    scene: Scene, *, loads: float = 1.0, sections: float = 1.0, springs: float = 1.0
) -> Scene:
    """``scene`` with its loads, sections or springs scaled: a case of its problem.

    Args:
        scene: the scene.
        loads: factor of every point force and moment and every distributed force.
        sections: factor of every beam's six section stiffnesses.
        springs: factor of every joint's ``stiffness``, ``rotational_stiffness`` and
            ``axial_stiffness`` and every support's ``stiffness``.

    Returns:
        A new scene (for :meth:`fenicsbeam.solver.Solver.resolve`, sweeps, parameter studies).

    """
    beams = tuple(
        replace(
            b,
            force_per_length=_times(loads, b.force_per_length),
            section=replace(
                b.section, **{k: sections * getattr(b.section, k) for k in _SECTION_KEYS}
            ),
        )
        for b in scene.beams
    )
    point = tuple(
        replace(ld, force=_times(loads, ld.force), moment=_times(loads, ld.moment))
        for ld in scene.loads
    )
    keys = ("stiffness", "rotational_stiffness", "axial_stiffness")
    joints = tuple(replace(j, **{k: springs * getattr(j, k) for k in keys}) for j in scene.joints)
    supports = tuple(replace(s, stiffness=springs * s.stiffness) for s in scene.supports)
    return replace(scene, beams=beams, loads=point, joints=joints, supports=supports)


_SECTION_KEYS = ("EA", "GA1", "GA2", "GJ", "EI1", "EI2")


def _times(factor: float, v: Vector) -> Vector:
    return (factor * v[0], factor * v[1], factor * v[2])


def _finite_vector(value: Any, where: _Where, key: str) -> None:
    if len(value) != 3 or not all(math.isfinite(float(c)) for c in value):
        where.fail(f"{key} must be 3 finite numbers, got {value!r}", key)


def _differ(keys: Sequence[str]) -> str:
    return "differs" if len(keys) == 1 else "differ"


def _differences(a: Any, b: Any) -> list[str]:
    """The fields of two dataclasses of one type whose values differ."""
    return [f for f in a.__dataclass_fields__ if getattr(a, f) != getattr(b, f)]


def check_geometry(scene: Scene) -> None:
    """Check the reference curves of a scene: mesh files, start frames and joint ends.

    Builds each beam's centreline (reading its mesh file, if any), then checks that a beam's
    ``normal`` is not along the tangent at its start, and that each joint's parent end and
    child start coincide (to 1e-8 of the longer beam). Runs the same way on every rank (no
    collective call), before any distributed set-up.

    Raises:
        SceneError: naming the beam or joint at fault, at its key's line when the scene was
            read from a file.

    """
    from fenicsbeam.centreline import centreline  # numpy; centreline.py imports this module

    curves = []
    for i, beam in enumerate(scene.beams):
        where = _at(scene, "beam", i, f"[[beam]] {beam.name!r}")
        key = "mesh" if beam.mesh is not None else "arc" if beam.arc is not None else "end"
        try:
            curve = centreline(replace(beam, normal=None))
        except SceneError as err:
            message = str(err).removeprefix(f"beam {beam.name!r}: ")
            where.fail(f"{key!r}: {message}" if key == "mesh" else message, key)
        if beam.normal is not None:
            tangent = tuple(float(x) for x in curve.tangent(0.0)[0])
            if abs(_cos(beam.normal, tangent)) > 1 - _TOL:
                t = ", ".join(f"{x:.6g}" for x in tangent)
                where.fail(f"'normal' is parallel to the tangent ({t}) at the start", "normal")
        curves.append(curve)

    index = {b.name: i for i, b in enumerate(scene.beams)}
    for i, joint in enumerate(scene.joints):
        parent, child = curves[index[joint.parent]], curves[index[joint.child]]
        end = parent.position([parent.length])[0]
        gap = _norm([float(a - b) for a, b in zip(end, child.position([0.0])[0], strict=True)])
        if not gap <= _GAP * max(parent.length, child.length):
            _at(scene, "joint", i, f"[[joint]] {joint.name!r}").fail(
                f"the end of {joint.parent!r} and the start of {joint.child!r} are {gap:.3g} "
                "apart; they must coincide"
            )


def parse_scene(
    data: Mapping[str, Any],
    *,
    source: str = "<scene>",
    base_dir: Path | None = None,
    lines: Mapping[KeyPath, int] | None = None,
) -> Scene:
    """Validate a scene given as nested mappings (e.g. parsed TOML).

    Args:
        data: the top-level table with ``solver``, ``beam``, ``support``, ``load`` and
            ``joint``.
        source: name put at the start of every error message (usually the file name).
        base_dir: folder in which relative ``mesh`` paths are looked up first; the current
            directory is tried next.
        lines: key path -> line of the data in the scene file (see
            :func:`fenicsbeam.toml_lines.key_lines`); messages then read
            ``source:line: ...``. Without it they read ``source: ...``.

    Returns:
        The validated scene; vectors are float tuples, arc directions and axes, pivot axes
        and joint axes are normalised, mesh paths are resolved, unnamed joints are called
        ``"<parent>-<child>"``.

    Raises:
        SceneError: naming the table, the beam or joint (or the entry's index) and the key at
            fault; or, once all tables are parsed, what makes the scene unsolvable
            (:func:`check_scene`: a beam that is the child of two joints, joints forming a
            cycle, a group of beams without any support, unsupported pivots;
            :func:`check_geometry`: an unreadable mesh file, a normal along the start
            tangent, joint ends that do not meet).

    """
    lines = {} if lines is None else lines
    top = _Where(source, "", (), lines)
    if not isinstance(data, Mapping):
        top.fail(f"a scene must be a table, got {_type_name(data)}")
    for key in data:
        if key not in _TABLES:
            top.fail(f"unknown table {key!r} (allowed: {', '.join(_TABLES)})", key)
    solver = _parse_solver(data, top)

    def label(table: str, entry: Mapping[str, Any], i: int) -> str:
        name = entry.get("name")
        ok = isinstance(name, str) and name.strip() and name.isprintable()
        return f"[[{table}]] {name!r}" if ok else f"[[{table}]] #{i + 1}"

    beams: dict[str, Beam] = {}
    for i, table in enumerate(_tables(data, "beam", top)):
        where = _Where(source, label("beam", table, i), ("beam", i), lines)
        beam = _parse_beam(table, where, base_dir)
        if beam.name in beams:
            _Where(source, f"[[beam]] #{i + 1}", ("beam", i), lines).fail(
                f"duplicate beam name {beam.name!r}", "name"
            )
        beams[beam.name] = beam
    if not beams:
        top.fail("a scene needs at least one [[beam]]", "beam")

    supports: dict[tuple[str, str], Support] = {}
    for i, table in enumerate(_tables(data, "support", top)):
        where = _Where(source, f"[[support]] #{i + 1}", ("support", i), lines)
        support = _parse_support(table, where, beams)
        if (support.beam, support.at) in supports:
            where.fail(f"beam {support.beam!r} already has a support at its {support.at}", "at")
        supports[support.beam, support.at] = support

    loads = tuple(
        _parse_load(table, _Where(source, f"[[load]] #{i + 1}", ("load", i), lines), beams)
        for i, table in enumerate(_tables(data, "load", top))
    )

    joints: dict[str, Joint] = {}
    for i, table in enumerate(_tables(data, "joint", top)):
        where = _Where(source, label("joint", table, i), ("joint", i), lines)
        joint = _parse_joint(table, where, beams)
        if joint.name in joints:
            default = "" if "name" in table else " (the default name; give a 'name')"
            _Where(source, f"[[joint]] #{i + 1}", ("joint", i), lines).fail(
                f"duplicate joint name {joint.name!r}{default}", "name"
            )
        joints[joint.name] = joint

    scene = Scene(
        beams=tuple(beams.values()),
        supports=tuple(supports.values()),
        loads=loads,
        joints=tuple(joints.values()),
        solver=solver,
        source=source,
        lines=lines,
    )
    check_scene(scene)
    check_geometry(scene)
    return scene


def _toml_error(source: str, raw: bytes, err: Exception) -> SceneError:
    """``source:line:col: invalid TOML: ...`` from a decoding error."""
    if isinstance(err, UnicodeDecodeError):
        line = raw.count(b"\n", 0, err.start) + 1
        col = err.start - (raw.rfind(b"\n", 0, err.start) + 1) + 1
        return SceneError(f"{source}:{line}:{col}: invalid TOML: not UTF-8 ({err.reason})")
    text = str(err)
    message, _, position = text.rpartition(" (at ")
    if position.startswith("line "):  # "line 2, column 8)"
        line_text, _, col_text = position.rstrip(")").partition(", column ")
        return SceneError(
            _one_line(f"{source}:{line_text[5:]}:{col_text}: invalid TOML: {message}")
        )
    if position == "end of document)":
        decoded = raw.decode("utf-8", errors="replace")
        line = decoded.count("\n") + 1
        col = len(decoded) - (decoded.rfind("\n") + 1) + 1
        return SceneError(
            _one_line(f"{source}:{line}:{col}: invalid TOML: {message} (at end of document)")
        )
    return SceneError(_one_line(f"{source}: invalid TOML: {text}"))


def _load(path: Path, raw: bytes | None, read_error: str | None) -> Scene:
    """Parse and validate the bytes of a scene file (``read_error``: why it has none)."""
    source = str(path)
    if raw is None:
        raise SceneError(f"{source}: cannot read scene file: {read_error}")
    try:
        text = raw.decode("utf-8")
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise _toml_error(source, raw, err) from None
    return parse_scene(data, source=source, base_dir=path.parent, lines=key_lines(text))


def load_scene(path: str | Path, *, comm: MPI.Comm | None = None) -> Scene:
    """Read and validate a TOML scene file.

    Every error message starts with ``<path>:<line>:`` (``<path>:<line>:<column>:`` for
    malformed TOML), the line of the key at fault or of its table.

    Args:
        path: the scene file; relative ``mesh`` paths are looked up in its folder first, then
            in the current directory.
        comm: with a communicator (collective), rank 0 reads the file and broadcasts it, and
            the ranks agree on the outcome: either all return the same scene or all raise
            the same SceneError (the first rank's that failed, e.g. on a mesh file another
            rank could read). Without one, the result depends on this process alone.

    Returns:
        The validated scene, with ``source`` set to ``path``.

    Raises:
        SceneError: if the file cannot be read, is not valid TOML, or is not a valid scene.

    """
    path = Path(path)
    raw: bytes | None = None
    read_error: str | None = None
    if comm is None or comm.rank == 0:
        try:
            raw = path.read_bytes()
        except OSError as err:
            read_error = err.strerror or str(err)
    if comm is None or comm.size == 1:
        return _load(path, raw, read_error)
    raw, read_error = comm.bcast((raw, read_error), root=0)
    scene: Scene | None = None
    error: str | None = None
    try:
        scene = _load(path, raw, read_error)
    except SceneError as err:
        error = str(err)
    errors = comm.allgather(error)
    first = next((e for e in errors if e is not None), None)
    if first is not None:
        raise SceneError(first)
    assert scene is not None
    return scene
