"""Hypothesis strategies for scene files: valid chains, their TOML text, and corruptions.

A scene is built as the plain data ``tomllib`` would return (nested dicts and lists), then
written as TOML by :func:`render` in a drawn layout (inline or sub-tables, one-line or
multi-line arrays, comments, blank lines), which also says on which line each key is: the
oracle for the line numbers in error messages and for :mod:`fenicsbeam.toml_lines`.
"""

from __future__ import annotations

import copy
import json
import math
import re
from dataclasses import dataclass, replace
from typing import Any

from hypothesis import strategies as st

from fenicsbeam.toml_lines import KeyPath

Data = dict[str, Any]

# --------------------------------------------------------------------------------------------
# Vectors
# --------------------------------------------------------------------------------------------


def norm(v: list[float]) -> float:
    return math.sqrt(sum(x * x for x in v))


def unit(v: list[float]) -> list[float]:
    n = norm(v)
    return [x / n for x in v]


def cross(a: list[float], b: list[float]) -> list[float]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def dot(a: list[float], b: list[float]) -> float:
    return sum(x * y for x, y in zip(a, b, strict=True))


def coordinates(low: float = -5.0, high: float = 5.0) -> st.SearchStrategy[float]:
    """Floats of moderate size, rounded so that the TOML text stays short."""
    return st.floats(low, high, allow_nan=False).map(lambda x: round(x, 3))


def vectors(low: float = -5.0, high: float = 5.0) -> st.SearchStrategy[list[float]]:
    return st.lists(coordinates(low, high), min_size=3, max_size=3)


@st.composite
def directions(draw: st.DrawFn, low: float = 0.5, high: float = 3.0) -> list[float]:
    """Vectors with ``low <= |v| <= high`` (about: rounded to 3 decimals), any direction."""
    theta = draw(st.floats(0.0, math.pi))
    phi = draw(st.floats(0.0, 2 * math.pi))
    size = draw(st.floats(low, high))
    v = [math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)]
    return [round(size * x, 3) for x in v]


@st.composite
def across(draw: st.DrawFn, v: list[float]) -> list[float]:
    """Vectors at least about 30 degrees away from ``v`` and ``-v``."""
    w = draw(directions())
    if abs(dot(unit(w), unit(v))) < 0.85:
        return w
    axis = [0.0, 0.0, 0.0]
    axis[min(range(3), key=lambda i: abs(v[i]))] = 1.0
    return [round(x, 3) for x in unit(cross(v, axis))]  # at 90 degrees


# --------------------------------------------------------------------------------------------
# Valid scenes: a chain b0 -> b1 -> ..., b0 clamped at its start
# --------------------------------------------------------------------------------------------

# No "-" in names: the default joint names "<parent>-<child>" stay distinct.
NAMES = st.text("abcdefghijklmnopqrstuvwxyz0123456789_. ", min_size=1, max_size=6).filter(
    lambda s: s.strip() == s and s != ""
)
JOINT_KINDS = ("revolute", "prismatic", "cylindrical", "rigid", "spherical")


@st.composite
def sections(draw: st.DrawFn, *, material: bool) -> Data:
    """Stiffness keys of a beam: direct (with or without shorthands) or material."""
    if not material:
        ea = draw(st.floats(1e2, 1e4))
        keys: Data = {"EA": ea, "GJ": draw(st.floats(0.5, 5))}
        if draw(st.booleans()):
            keys |= {"GA": ea, "EI": draw(st.floats(0.5, 5))}
        else:
            keys |= {"GA1": ea, "GA2": 0.8 * ea, "EI1": draw(st.floats(0.5, 5)), "EI2": 2.0}
        return {k: round(v, 4) for k, v in keys.items()}
    keys = {"E": draw(st.sampled_from([1e4, 7e4, 2.1e5]))}
    if draw(st.booleans()):
        keys["nu"] = draw(st.sampled_from([0.0, 0.3, 0.49, -0.5]))
    else:
        keys["G"] = keys["E"] / 2.6
    shape = draw(st.sampled_from(["rectangle", "circle", "tube"]))
    size = draw(st.sampled_from([0.05, 0.1, 0.2]))
    keys["section"] = {
        "rectangle": {"shape": "rectangle", "width": size, "height": size / 2},
        "circle": {"shape": "circle", "radius": size},
        "tube": {"shape": "tube", "outer_radius": size, "inner_radius": size / 2},
    }[shape]
    if draw(st.booleans()):
        keys["shear_factor"] = 0.7
    return keys


@st.composite
def joints(draw: st.DrawFn, parent: str, child: str, *, solvable: bool) -> Data:
    kind = draw(st.sampled_from(JOINT_KINDS))
    joint: Data = {"kind": kind, "parent": parent, "child": child}
    if draw(st.booleans()):
        joint["name"] = f"j{parent}-{child}"
    stiffness = st.floats(0.5, 5.0) if solvable else st.floats(0.0, 5.0)
    if kind in ("revolute", "prismatic", "cylindrical"):
        joint["axis"] = draw(directions())
    if kind in ("revolute", "prismatic", "spherical"):
        joint["stiffness"] = round(draw(stiffness), 3)
    if kind == "cylindrical":
        joint["rotational_stiffness"] = round(draw(stiffness), 3)
        joint["axial_stiffness"] = round(draw(stiffness), 3)
    if kind in ("revolute", "cylindrical") and draw(st.booleans()):
        joint["law"] = draw(st.sampled_from(["sine", "linear"]))
    if kind in ("prismatic", "cylindrical"):
        if draw(st.booleans()):
            joint["axis_frame"] = draw(st.sampled_from(["parent", "global"]))
        if draw(st.booleans()):
            joint["max_slide"] = round(draw(st.floats(0.05, 0.5)), 3)
    return joint


@st.composite
def valid_scenes(
    draw: st.DrawFn, *, beams: tuple[int, int] = (1, 4), solvable: bool = False
) -> Data:
    """A valid scene: a chain of straight and arc beams, each joined to the one before.

    With ``solvable``: 2 or 3 beams, positive spring stiffnesses, no distributed load, one
    load at the last beam's end with a non-zero force and a non-zero dead or follower
    moment, degree 1 or 2 -- four form shapes in all (degree x moment type).
    """
    n = draw(st.integers(*beams))
    names = draw(st.lists(NAMES, min_size=n, max_size=n, unique=True))
    point = draw(vectors())
    beam_list: list[Data] = []
    for name in names:
        beam: Data = {
            "name": name,
            "elements": draw(st.integers(2, 4) if solvable else st.integers(1, 8)),
        }
        beam["start"] = list(point)  # no aliasing: corruptions change one list
        if draw(st.booleans()):
            step = draw(directions())
            end = [round(p + s, 3) for p, s in zip(point, step, strict=True)]
            if norm([e - p for e, p in zip(end, point, strict=True)]) < 0.4:
                end = [point[0] + 1.0, point[1], point[2]]
            beam["end"] = end
            tangent = [e - p for e, p in zip(end, point, strict=True)]
            point = end
        else:
            direction = draw(directions())
            axis = cross(direction, draw(across(direction)))
            radius = round(draw(st.floats(0.5, 3.0)), 3)
            angle = round(draw(st.floats(10.0, 90.0 if solvable else 300.0)), 2)
            beam["arc"] = {"radius": radius, "angle": angle, "direction": direction, "axis": axis}
            t0, a = unit(direction), unit(axis)
            n0 = cross(a, t0)
            phi = math.radians(angle)
            point = [
                p + radius * n + radius * (math.sin(phi) * t - math.cos(phi) * n)
                for p, t, n in zip(point, t0, n0, strict=True)
            ]
            tangent = direction
        if draw(st.booleans()):
            beam["normal"] = draw(across(tangent))
        beam |= draw(sections(material=not solvable and draw(st.booleans())))
        if not solvable and draw(st.booleans()):
            beam["force_per_length"] = draw(vectors(-1, 1))
        beam_list.append(beam)

    data: Data = {"beam": beam_list}
    if solvable or draw(st.booleans()):
        solver: Data = {}
        if solvable:
            solver = {"degree": draw(st.integers(1, 2)), "steps": draw(st.integers(2, 5))}
        else:
            for key, strategy in (
                ("degree", st.integers(1, 3)),
                ("steps", st.integers(1, 20)),
                ("max_iterations", st.integers(1, 50)),
                ("max_cuts", st.integers(0, 8)),
                ("rtol", st.sampled_from([1e-12, 1e-10, 1e-6])),
                ("stol", st.sampled_from([1e-14, 1e-12])),
                ("linear_solver", st.sampled_from(["auto", "band", "petsc", "mumps"])),
                ("path", st.sampled_from(["load", "arclength"])),
                ("max_steps", st.integers(1, 500)),
                ("stability", st.booleans()),
            ):
                if draw(st.booleans()):
                    solver[key] = draw(strategy)
        data = {"solver": solver} | data
    root = names[0]
    if solvable or draw(st.booleans()):
        data["support"] = [{"beam": root, "at": "start", "kind": "clamp"}]
    else:
        data["support"] = [
            {"beam": root, "at": "start", "kind": "pivot", "axis": draw(directions())}
            | ({"stiffness": round(draw(st.floats(0, 5)), 3)} if draw(st.booleans()) else {})
        ]
    if solvable:
        moment = draw(directions(0.05, 0.3))
        data["load"] = [
            {
                "beam": names[-1],
                "at": "end",
                "force": draw(directions(0.05, 0.3)),
                "moment": moment,
                "moment_type": draw(st.sampled_from(["dead", "follower"])),
            }
        ]
    else:
        loads = []
        for _ in range(draw(st.integers(0, 3))):
            load: Data = {
                "beam": draw(st.sampled_from(names)),
                "at": draw(st.sampled_from(["start", "end"])),
            }
            for key in ("force", "moment"):
                if draw(st.booleans()):
                    load[key] = draw(vectors(-1, 1))
            if draw(st.booleans()):
                load["moment_type"] = draw(st.sampled_from(["dead", "follower"]))
            loads.append(load)
        if loads:
            data["load"] = loads
    joint_list = [
        draw(joints(parent, child, solvable=solvable))
        for parent, child in zip(names, names[1:], strict=False)
    ]
    if joint_list:
        data["joint"] = joint_list
    return data


# --------------------------------------------------------------------------------------------
# TOML text with the line of every key
# --------------------------------------------------------------------------------------------

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


@dataclass(frozen=True)
class Layout:
    """How to write a scene: the drawn choices of :func:`layouts`."""

    inline_tables: bool = True  # arc = {...} (else [beam.arc])
    multiline_arrays: bool = False  # one entry per line
    comments: bool = False
    blank_lines: bool = False
    inline_beams: bool = False  # beam = [{...}, ...] instead of [[beam]]


layouts = st.builds(
    Layout,
    inline_tables=st.booleans(),
    multiline_arrays=st.booleans(),
    comments=st.booleans(),
    blank_lines=st.booleans(),
    inline_beams=st.booleans(),
)


def key_text(key: str) -> str:
    return key if _BARE.match(key) else json.dumps(key, ensure_ascii=False)


def value_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(value_text(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{key_text(k)} = {value_text(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


class _Writer:
    def __init__(self, layout: Layout):
        self.layout = layout
        self.lines: list[str] = []
        self.where: dict[KeyPath, int] = {}

    def line(self, text: str, path: KeyPath | None = None) -> None:
        self.lines.append(text)
        if path is not None:
            self.where.setdefault(path, len(self.lines))

    def value(self, path: KeyPath, key: str, value: Any) -> None:
        """``key = value``: arrays of scalars one entry per line with ``multiline_arrays``."""
        prefix = f"{key_text(key)} = "
        comment = "  # a comment" if self.layout.comments else ""
        flat = isinstance(value, list) and not any(isinstance(v, list | dict) for v in value)
        if self.layout.multiline_arrays and flat and value:
            self.line(prefix + "[", path)
            for i, v in enumerate(value):
                self.line(f"    {value_text(v)},", (*path, i))
            self.line("]" + comment)
            return
        self.line(prefix + value_text(value) + comment, path)
        self._record_inline(path, value)

    def _record_inline(self, path: KeyPath, value: Any) -> None:
        n = len(self.lines)
        if isinstance(value, list):
            for i, v in enumerate(value):
                self.where.setdefault((*path, i), n)
                self._record_inline((*path, i), v)
        elif isinstance(value, dict):
            for k, v in value.items():
                self.where.setdefault((*path, k), n)
                self._record_inline((*path, k), v)

    def table(self, path: KeyPath, header: str, table: Data) -> None:
        """A ``[header]`` or ``[[header]]`` line and the table's keys."""
        if self.layout.blank_lines:
            self.line("")
        self.line(header, path)
        self.body(path, ".".join(key_text(str(p)) for p in path if isinstance(p, str)), table)

    def body(self, path: KeyPath, dotted: str, table: Data) -> None:
        subtables = []
        for key, value in table.items():
            if isinstance(value, dict) and value and not self.layout.inline_tables:
                subtables.append((key, value))
            else:
                self.value((*path, key), key, value)
        for key, value in subtables:
            self.table((*path, key), f"[{dotted}.{key_text(key)}]", value)


def render(data: Data, layout: Layout = Layout()) -> tuple[str, dict[KeyPath, int]]:
    """TOML text of ``data`` and the line of every table, key and array entry in it.

    Top-level scalars and arrays come first, then tables (``[solver]``, ...), then arrays of
    tables (``[[beam]]``, ...; with ``inline_beams`` the beams are one inline array).
    """
    w = _Writer(layout)
    if layout.comments:
        w.line("# a scene written by the property tests")

    def is_tables(v: Any) -> bool:
        return isinstance(v, list) and bool(v) and all(isinstance(t, dict) for t in v)

    inline_beams = layout.inline_beams and is_tables(data.get("beam"))
    for key, value in data.items():
        if key == "beam" and inline_beams:
            w.line("beam = [", ("beam",))
            for i, t in enumerate(value):
                w.line(f"    {value_text(t)},", ("beam", i))
                w._record_inline(("beam", i), t)
            w.line("]")
        elif not isinstance(value, dict) and not is_tables(value):
            w.value((key,), key, value)
    for key, value in data.items():
        if isinstance(value, dict):
            w.table((key,), f"[{key_text(key)}]", value)
    for key, value in data.items():
        if is_tables(value) and not (key == "beam" and inline_beams):
            for i, t in enumerate(value):
                w.where.setdefault((key,), len(w.lines) + 1 + layout.blank_lines)
                w.table((key, i), f"[[{key_text(key)}]]", t)
    return "\n".join(w.lines) + "\n", w.where


# --------------------------------------------------------------------------------------------
# Corruptions: one fault each, the text the message must contain and where it may point
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Corruption:
    """A scene with one fault.

    Attributes:
        data: the corrupted scene.
        what: a short name of the fault (for the report of a failing example).
        says: text the error message must contain (the key, beam or joint at fault).
        at: key paths whose line the message may give (the key, else its table).
        kind: the kind of fault (the name of the function that made it).
    """

    data: Data
    what: str
    says: str
    at: tuple[KeyPath, ...]
    kind: str = ""


POSITIVE = {"elements", "EA", "GA", "GA1", "GA2", "GJ", "EI", "EI1", "EI2", "E", "G",
            "shear_factor", "radius", "angle", "width", "height", "outer_radius", "rtol",
            "stol", "max_slide", "degree", "steps", "max_iterations", "max_steps"}  # fmt: skip
NON_NEGATIVE = {"stiffness", "rotational_stiffness", "axial_stiffness", "inner_radius",
                "max_cuts"}  # fmt: skip
INTEGERS = {"elements", "degree", "steps", "max_iterations", "max_cuts", "max_steps"}
NONZERO_VECTORS = {"normal", "direction", "axis"}
REQUIRED = {
    "beam": ("name", "elements"),
    "support": ("beam", "at", "kind"),
    "load": ("beam", "at"),
    "joint": ("kind", "parent", "child"),
}
CHOICES = {
    "kind": "hinge",
    "at": "middle",
    "moment_type": "spin",
    "law": "cosine",
    "axis_frame": "child",
    "shape": "hexagon",
    "linear_solver": "cholesky",
    "path": "spiral",
}
ALWAYS_BAD = [math.nan, math.inf, -math.inf, "1.0", True, False, [1.0], {"x": 1}]


def _leaves(data: Data) -> list[tuple[KeyPath, Any]]:
    """Every (path, value) below the top-level tables."""
    out: list[tuple[KeyPath, Any]] = []

    def walk(path: KeyPath, value: Any) -> None:
        out.append((path, value))
        if isinstance(value, dict):
            for k, v in value.items():
                walk((*path, k), v)
        elif isinstance(value, list):
            for i, v in enumerate(value):
                walk((*path, i), v)

    for key, value in data.items():
        walk((key,), value)
    return out


def _get(data: Any, path: KeyPath) -> Any:
    for p in path:
        data = data[p]
    return data


def _key_name(path: KeyPath) -> str:
    """How a message names the value at ``path``: ``'EA'`` or ``'start[1]'``."""
    if isinstance(path[-1], int):
        return f"'{path[-2]}[{path[-1]}]'"
    return f"'{path[-1]}'"


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


#: corruption kind -> fewest beams the scene needs for it
CORRUPTIONS = {
    "drop_required": 1, "unknown_key": 1, "bad_number": 1, "zero_vector": 1,
    "parallel_vectors": 1, "wrong_length": 1, "unknown_beam": 1, "bad_choice": 1,
    "bad_string": 1, "bad_boolean": 1, "duplicate_child": 3, "cycle": 2, "no_support": 1,
    "joint_gap": 2, "duplicate_name": 2, "wrong_table_type": 1, "pivot_spring_at_joint": 2,
    "mixed_stiffness": 1, "unprintable_name": 1, "missing_mesh": 1,
}  # fmt: skip


@st.composite
def corruptions(draw: st.DrawFn, data: Data, kind: str) -> Corruption:
    """One fault of ``kind`` (a key of :data:`CORRUPTIONS`) in a valid scene.

    ``data`` is not changed; it must have at least ``CORRUPTIONS[kind]`` beams.
    """
    d = copy.deepcopy(data)
    beams: list[Data] = d["beam"]
    names = [b["name"] for b in beams]

    def drop_required() -> Corruption:
        options: list[tuple[KeyPath, str]] = []
        for table, keys in REQUIRED.items():
            for i, entry in enumerate(d.get(table, [])):
                options += [((table, i, k), f"'{k}'") for k in keys if k in entry]
                if table == "joint" and "axis" in entry:
                    options.append(((table, i, "axis"), "'axis'"))
                if table == "support" and entry["kind"] == "pivot":
                    options.append(((table, i, "axis"), "'axis'"))
        for i, b in enumerate(beams):
            options += [(("beam", i, k), f"'{k}'") for k in ("end", "arc") if k in b]
            options += [(("beam", i, k), f"'{k}'") for k in ("EA", "GJ", "E", "section") if k in b]
            options += [(("beam", i, "GA"), "'GA1'")] if "GA" in b else []
            options += [(("beam", i, "EI1"), "'EI1'")] if "EI1" in b else []
            options += [(("beam", i, k), "'G' and 'nu'") for k in ("G", "nu") if k in b]
            for sub in ("arc", "section"):
                if sub in b:
                    options += [(("beam", i, sub, k), f"'{k}'") for k in b[sub]]
        path, says = draw(st.sampled_from(options))
        del _get(d, path[:-1])[path[-1]]
        return Corruption(d, f"drop {path}", says, (path[:-1],))

    def unknown_key() -> Corruption:
        key = draw(st.sampled_from(["colour", "EAA", "tip_load", "weight", "gap", "turns"]))
        tables: list[KeyPath] = [()]
        tables += [
            (t, i) for t in ("beam", "support", "load", "joint") for i in range(len(d.get(t, [])))
        ]
        tables += [
            ("beam", i, s) for i, b in enumerate(beams) for s in ("arc", "section") if s in b
        ]
        tables += [("solver",)] if "solver" in d else []
        path = draw(st.sampled_from(tables))
        _get(d, path)[key] = 1
        says = f"unknown table '{key}'" if path == () else f"unknown key '{key}'"
        return Corruption(d, f"unknown key {key} in {path}", says, ((*path, key),))

    def bad_number() -> Corruption:
        options = [(p, v) for p, v in _leaves(d) if _is_number(v)]
        path, value = draw(st.sampled_from(options))
        name = next(p for p in reversed(path) if isinstance(p, str))
        bad: list[Any] = list(ALWAYS_BAD)
        if name in INTEGERS:
            bad += [2.5, -1]
        if name in POSITIVE:
            bad += [0, 0.0, -1.5, -abs(value) - 1]
        if name in NON_NEGATIVE:
            bad += [-0.25, -abs(value) - 1]
        if name == "nu":
            bad += [0.5, -1, 2.0]
        if name == "angle":
            bad += [3601.0]
        if name == "degree":
            bad += [4]
        new = draw(st.sampled_from(bad))
        _get(d, path[:-1])[path[-1]] = new
        return Corruption(d, f"{path} = {new!r}", _key_name(path), (path, path[:-1]))

    def zero_vector() -> Corruption:
        options = [p for p, v in _leaves(d) if p[-1] in NONZERO_VECTORS and isinstance(v, list)]
        options += [("beam", i, "end") for i, b in enumerate(beams) if "end" in b]
        path = draw(st.sampled_from(options))
        if path[-1] == "end":
            _get(d, path[:-1])["end"] = list(_get(d, path[:-1])["start"])
            return Corruption(d, f"{path} = start", "'end' equals 'start'", (path,))
        _get(d, path[:-1])[path[-1]] = [0.0, 0.0, -0.0]
        return Corruption(d, f"{path} = 0", f"'{path[-1]}' must be non-zero", (path,))

    def parallel_vectors() -> Corruption:
        options: list[tuple[int, str]] = []
        for i, b in enumerate(beams):
            options.append((i, "normal"))
            if "arc" in b:
                options += [(i, "arc-axis"), (i, "arc-skew")]
        i, what = draw(st.sampled_from(options))
        b = beams[i]
        scale = draw(st.sampled_from([1.0, -2.0, 0.5]))
        if what == "normal":
            if "end" in b:
                tangent = [e - s for e, s in zip(b["end"], b["start"], strict=True)]
            else:
                tangent = b["arc"]["direction"]
            b["normal"] = [scale * x for x in tangent]
            return Corruption(
                d,
                f"beam {i} normal along tangent",
                "'normal' is parallel",
                (("beam", i, "normal"),),
            )
        arc = b["arc"]
        if what == "arc-axis":
            arc["axis"] = [scale * x for x in arc["direction"]]
            says = "'direction' is parallel to 'axis'"
        else:
            arc["axis"] = [
                a + 0.1 * t for a, t in zip(unit(arc["axis"]), unit(arc["direction"]), strict=True)
            ]
            says = "'direction' must be orthogonal to 'axis'"
        return Corruption(d, f"beam {i} {what}", says, (("beam", i, "arc", "direction"),))

    def wrong_length() -> Corruption:
        options = [p for p, v in _leaves(d) if isinstance(v, list) and len(v) == 3
                   and all(_is_number(x) for x in v)]  # fmt: skip
        path = draw(st.sampled_from(options))
        v = _get(d, path)
        _get(d, path[:-1])[path[-1]] = draw(st.sampled_from([v[:2], [*v, 1.0], [], v[:1]]))
        return Corruption(d, f"{path} length", f"'{path[-1]}' must be a list of 3 numbers", (path,))

    def unknown_beam() -> Corruption:
        references = {"support": ("beam",), "load": ("beam",), "joint": ("parent", "child")}
        options = [
            (t, i, k)
            for t, keys in references.items()
            for i in range(len(d.get(t, [])))
            for k in keys
        ]
        path = draw(st.sampled_from(options))
        _get(d, path[:-1])[path[-1]] = "nowhere"
        return Corruption(d, f"{path} = nowhere", f"'{path[-1]}' 'nowhere' is not defined", (path,))

    def bad_choice() -> Corruption:
        options = [p for p, v in _leaves(d) if isinstance(v, str) and p[-1] in CHOICES]
        path = draw(st.sampled_from(options))
        _get(d, path[:-1])[path[-1]] = CHOICES[str(path[-1])]
        return Corruption(d, f"{path} bad choice", f"'{path[-1]}' must be one of", (path,))

    def bad_string() -> Corruption:
        options = [p for p, v in _leaves(d) if isinstance(v, str)]
        path = draw(st.sampled_from(options))
        new = draw(st.sampled_from([3, 2.5, True, [], "", "  "]))
        _get(d, path[:-1])[path[-1]] = new
        key = str(path[-1])
        says = f"'{key}' must not be empty" if isinstance(new, str) else f"'{key}' must be a string"
        return Corruption(d, f"{path} = {new!r}", says, (path,))

    def bad_boolean() -> Corruption:
        path: KeyPath = ("solver", "stability")  # the one boolean
        d.setdefault("solver", {})
        new = draw(st.sampled_from([1, 0, "true", "yes", 1.0, [True]]))
        _get(d, path[:-1])[path[-1]] = new
        return Corruption(d, f"{path} = {new!r}", f"'{path[-1]}' must be true or false", (path,))

    def duplicate_child() -> Corruption:
        child = draw(st.sampled_from(names[1:]))
        parent = draw(
            st.sampled_from([n for n in names if n != child and n != names[names.index(child) - 1]])
        )
        d["joint"].append({"kind": "rigid", "parent": parent, "child": child, "name": "extra"})
        at = ("joint", len(d["joint"]) - 1, "child")
        return Corruption(
            d, f"second parent {parent} of {child}", f"beam {child!r} is already the child", (at,)
        )

    def cycle() -> Corruption:
        d["joint"].append({"kind": "spherical", "parent": names[-1], "child": names[0]})
        return Corruption(d, "cycle", "joints form a cycle", (("joint", len(d["joint"]) - 1),))

    def no_support() -> Corruption:
        del d["support"]
        says = f"beam {names[0]!r} has no support" if len(names) == 1 else f"beams {names[0]!r}"
        return Corruption(d, "no support", says, (("beam", 0),))

    def joint_gap() -> Corruption:
        i = draw(st.integers(1, len(beams) - 1))
        shift = draw(st.sampled_from([[0.1, 0.0, 0.0], [0.0, -0.5, 0.2], [0.0, 0.0, 1e-3]]))
        for b in beams[i:]:  # move the rest of the chain: only joint i - 1 breaks
            b["start"] = [x + s for x, s in zip(b["start"], shift, strict=True)]
            if "end" in b:
                b["end"] = [x + s for x, s in zip(b["end"], shift, strict=True)]
        says = f"the end of {names[i - 1]!r} and the start of {names[i]!r} are"
        return Corruption(d, f"gap before {names[i]}", says, (("joint", i - 1),))

    def duplicate_name() -> Corruption:
        i = draw(st.integers(1, len(beams) - 1))
        beams[i]["name"] = names[0]
        return Corruption(
            d,
            f"beam {i} named {names[0]}",
            f"duplicate beam name {names[0]!r}",
            (("beam", i, "name"),),
        )

    def wrong_table_type() -> Corruption:
        key = draw(st.sampled_from(["beam", "support", "solver", "joint", "load"]))
        # [{"a": 1}] is written [[solver]]: an array of tables where a table belongs
        d[key] = draw(st.sampled_from([3, "x", [1, 2]] + ([[{"a": 1}]] if key == "solver" else [])))
        says = f"'{key}' must be {'a table' if key == 'solver' else 'an array of tables'}"
        return Corruption(d, f"{key} = {d[key]!r}", says, ((key,),))

    def pivot_spring_at_joint() -> Corruption:
        d["support"].append(
            {"beam": names[1], "at": "start", "kind": "pivot", "axis": [0, 0, 1], "stiffness": 2.0}
        )
        at = ("support", len(d["support"]) - 1, "stiffness")
        return Corruption(
            d, "pivot spring at a joint", f"a pivot spring at the start of {names[1]!r}", (at,)
        )

    def mixed_stiffness() -> Corruption:
        i = draw(st.integers(0, len(beams) - 1))
        b = beams[i]
        key = "EA" if "E" in b else "E"
        b[key] = 10.0
        return Corruption(
            d, f"beam {i} mixed", "mixes direct stiffnesses", (("beam", i, "E"), ("beam", i))
        )

    def unprintable_name() -> Corruption:
        i = draw(st.integers(0, len(beams) - 1))
        beams[i]["name"] = draw(st.sampled_from(["a\nb", "tab\t", "bell\x07"]))
        return Corruption(
            d, f"beam {i} unprintable", "'name' must be printable", (("beam", i, "name"),)
        )

    def missing_mesh() -> Corruption:
        i = draw(st.integers(0, len(beams) - 1))
        beams[i].pop("end", None)
        beams[i].pop("arc", None)
        beams[i]["mesh"] = "absent.msh"
        return Corruption(
            d, f"beam {i} mesh", "mesh file 'absent.msh' not found", (("beam", i, "mesh"),)
        )

    assert len(beams) >= CORRUPTIONS[kind], f"{kind} needs {CORRUPTIONS[kind]} beams"
    makers = [
        drop_required, unknown_key, bad_number, zero_vector, parallel_vectors, wrong_length,
        unknown_beam, bad_choice, bad_string, bad_boolean, duplicate_child, cycle, no_support,
        joint_gap, duplicate_name, wrong_table_type, pivot_spring_at_joint, mixed_stiffness,
        unprintable_name, missing_mesh,
    ]  # fmt: skip
    (make,) = [f for f in makers if f.__name__ == kind]
    return replace(make(), kind=kind)
