"""Tests of scene parsing and validation (no DOLFINx needed)."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import pytest

from fenicsbeam.scene import (
    Arc,
    Beam,
    Joint,
    Load,
    Scene,
    SceneError,
    Section,
    SolverOptions,
    Support,
    load_scene,
    parse_scene,
)

MESHES = Path(__file__).resolve().parents[2] / "meshes"

# A valid beam as TOML key -> value text; cases change or drop keys.
BEAM = {
    "name": '"arm"',
    "elements": "4",
    "end": "[1, 0, 0]",
    "EA": "10",
    "GA": "5",
    "GJ": "2",
    "EI": "3",
}


def beam(drop: tuple[str, ...] = (), **changes: str | None) -> str:
    """Return a ``[[beam]]`` table: BEAM without ``drop`` and with ``changes`` (None drops)."""
    keys = {k: v for k, v in BEAM.items() if k not in drop} | changes
    return "[[beam]]\n" + "".join(f"{k} = {v}\n" for k, v in keys.items() if v is not None)


def material_beam(section: str | None, /, **changes: str | None) -> str:
    """Return a ``[[beam]]`` table with material stiffness and the given section."""
    direct = ("EA", "GA", "GJ", "EI")
    return beam(drop=direct, **({"E": "1000", "G": "400", "section": section} | changes))


def write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    """Write ``text`` to ``tmp_path / name`` and return the path."""
    path = tmp_path / name
    path.write_text(text)
    return path


RING = "direction = [3, 0, 0], axis = [0, 0, -2]"
SUPPORT = '[[support]]\nbeam = "arm"\nat = "start"\nkind = "clamp"\n'
PIVOT = '[[support]]\nbeam = "arm"\nat = "end"\nkind = "pivot"\naxis = [0, 0, 2]\n'
LOAD = '[[load]]\nbeam = "arm"\nat = "end"\n'
CLAMP_B = {"beam": "b", "at": "start", "kind": "clamp"}


def beams(*names: str) -> str:
    """Return straight ``[[beam]]`` tables, one after the other along x (a chain's geometry)."""
    return "".join(
        beam(name=f'"{n}"', start=f"[{i}, 0, 0]", end=f"[{i + 1}, 0, 0]")
        for i, n in enumerate(names)
    )


def clamp(name: str, at: str = "start") -> str:
    """Return a ``[[support]]`` clamping beam ``name`` at ``at``."""
    return f'[[support]]\nbeam = "{name}"\nat = "{at}"\nkind = "clamp"\n'


def joint(parent: str | None = "a", child: str | None = "b", **keys: str | None) -> str:
    """Return a ``[[joint]]`` table (revolute about z unless ``keys`` says otherwise).

    ``keys`` maps TOML keys to value text; a value ``None`` drops the key.
    """
    table = {"kind": '"revolute"', "axis": "[0, 0, 1]"} | keys
    if parent is not None:
        table["parent"] = f'"{parent}"'
    if child is not None:
        table["child"] = f'"{child}"'
    return "[[joint]]\n" + "".join(f"{k} = {v}\n" for k, v in table.items() if v is not None)


# Two beams a -> b, a clamped at its start: add one joint.
CHAIN = beams("a", "b") + clamp("a")
J = r"scene\.toml:\d+: \[\[joint\]\] "


def test_round_trip_direct_stiffness(tmp_path: Path) -> None:
    text = (
        "[solver]\ndegree = 3\nsteps = 5\nmax_iterations = 40\nmax_cuts = 0\nrtol = 1e-8\n"
        "stol = 1\nstep_rtol = 0\n"
        + beam(
            drop=("GA", "EI"),
            GA1="4",
            GA2="5.5",
            EI1="3",
            EI2="7",
            start="[1, 2, 3]",
            end="[2, 2, 3]",
            normal="[0, 2, 0]",
            force_per_length="[0, -1, 0]",
        )
        + beam(drop=("end",), name='"ring"', arc=f"{{radius = 2, angle = 90, {RING}}}")
        + SUPPORT
        + PIVOT
        + 'stiffness = 2.5\n[[support]]\nbeam = "ring"\nat = "end"\nkind = "clamp"\n'
        + LOAD
        + "force = [1, 2, 3]\nmoment = [0, 0, 6.283185307179586]\nmoment_type = 'follower'\n"
        + '[[load]]\nbeam = "ring"\nat = "start"\n'
    )
    scene = load_scene(write(tmp_path, text))
    arm, ring = scene.beams
    assert scene.source == str(tmp_path / "scene.toml")
    assert scene.solver == SolverOptions(
        degree=3, steps=5, max_iterations=40, max_cuts=0, rtol=1e-8, stol=1.0, step_rtol=0.0
    )
    assert arm.name == "arm" and arm.elements == 4
    assert arm.start == (1.0, 2.0, 3.0) and arm.end == (2.0, 2.0, 3.0)
    assert arm.arc is None and arm.mesh is None
    assert arm.normal == (0.0, 2.0, 0.0)
    assert arm.force_per_length == (0.0, -1.0, 0.0)
    assert all(type(x) is float for x in (*arm.start, *arm.end, *arm.force_per_length))
    assert arm.section == Section(EA=10, GA1=4, GA2=5.5, GJ=2, EI1=3, EI2=7)
    assert ring.end is None and ring.normal is None and ring.start == (0.0, 0.0, 0.0)
    assert ring.arc == Arc(radius=2.0, angle=90.0, direction=(1.0, 0.0, 0.0), axis=(0, 0, -1.0))
    assert ring.arc.length == pytest.approx(math.pi)
    assert ring.section == Section(EA=10, GA1=5, GA2=5, GJ=2, EI1=3, EI2=3)
    assert scene.supports == (
        Support(beam="arm", at="start", kind="clamp"),
        Support(beam="arm", at="end", kind="pivot", axis=(0.0, 0.0, 1.0), stiffness=2.5),
        Support(beam="ring", at="end", kind="clamp"),
    )
    assert scene.loads == (
        Load(
            beam="arm",
            at="end",
            force=(1, 2, 3),
            moment=(0, 0, 2 * math.pi),
            moment_type="follower",
        ),
        Load(beam="ring", at="start"),
    )
    assert scene.beam("ring") is ring


def test_defaults() -> None:
    scene = parse_scene(
        {
            "beam": [
                {"name": "b", "elements": 1, "end": [0, 0, 1], "EA": 1, "GA": 1, "GJ": 1, "EI": 1}
            ],
            "support": [{"beam": "b", "at": "start", "kind": "clamp"}],
        }
    )
    assert scene == Scene(beams=scene.beams, supports=(Support("b", "start", "clamp"),))
    assert scene.loads == () and scene.joints == ()
    assert scene.solver == SolverOptions()
    assert scene.source == "<scene>"
    assert scene.beams[0].force_per_length == (0.0, 0.0, 0.0)


def test_rectangle_section(tmp_path: Path) -> None:
    scene = load_scene(
        write(tmp_path, material_beam('{shape = "rectangle", width = 2, height = 1}') + SUPPORT)
    )
    # E = 1000, G = 400, A = 2, I1 = 2 * 1 / 12, I2 = 1 * 8 / 12, shear factor 5/6,
    # J (Roark, a = 1, b = 0.5) = 0.125 * (16/3 - 3.36 * 0.5 * (1 - 0.0625 / 12)) = 0.45776041...
    section = scene.beams[0].section
    assert section.EA == pytest.approx(2000.0)
    assert section.GA1 == section.GA2 == pytest.approx(2000.0 / 3)
    assert section.EI1 == pytest.approx(1000.0 / 6)
    assert section.EI2 == pytest.approx(2000.0 / 3)
    assert section.GJ == pytest.approx(400 * 0.4577604166666667)


def test_rectangle_torsion_is_symmetric_and_matches_square() -> None:
    def torsion(width: float, height: float) -> float:
        data = {
            "name": "b",
            "elements": 1,
            "end": [1, 0, 0],
            "E": 1.0,
            "G": 1.0,
            "section": {"shape": "rectangle", "width": width, "height": height},
        }
        return parse_scene({"beam": [data], "support": [CLAMP_B]}).beams[0].section.GJ

    assert torsion(2, 1) == pytest.approx(torsion(1, 2))
    assert torsion(1, 1) == pytest.approx(0.1408, rel=1e-3)  # exact 0.1406


def test_circle_section(tmp_path: Path) -> None:
    scene = load_scene(
        write(
            tmp_path,
            material_beam('{shape = "circle", radius = 2}', E="100", G=None, nu="0.25") + SUPPORT,
        )
    )
    # G = 100 / 2.5 = 40, A = 4 pi, I = 4 pi, J = 8 pi, shear factor 9/10
    section = scene.beams[0].section
    assert section == pytest.approx(
        Section(
            EA=400 * math.pi,
            GA1=144 * math.pi,
            GA2=144 * math.pi,
            GJ=320 * math.pi,
            EI1=400 * math.pi,
            EI2=400 * math.pi,
        )
    )


def test_tube_section_and_shear_factor(tmp_path: Path) -> None:
    section_text = '{shape = "tube", outer_radius = 2, inner_radius = 1}'
    scene = load_scene(write(tmp_path, material_beam(section_text, E="10", G="4") + SUPPORT))
    # A = 3 pi, I = 15 pi / 4, J = 15 pi / 2, shear factor 1/2
    section = scene.beams[0].section
    assert section.EA == pytest.approx(30 * math.pi)
    assert section.GA1 == section.GA2 == pytest.approx(6 * math.pi)
    assert section.EI1 == section.EI2 == pytest.approx(37.5 * math.pi)
    assert section.GJ == pytest.approx(30 * math.pi)
    scene = load_scene(write(tmp_path, material_beam(section_text, shear_factor="0.25") + SUPPORT))
    assert scene.beams[0].section.GA1 == pytest.approx(0.25 * 400 * 3 * math.pi)


def test_mesh_path_relative_to_scene_then_cwd(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "scenes" / "meshes").mkdir(parents=True)
    helix = (MESHES / "helix.msh").read_text()  # starts at (1, 0, 0)
    (tmp_path / "scenes" / "meshes" / "helix.msh").write_text(helix)
    (tmp_path / "other.msh").write_text(helix)
    monkeypatch.chdir(tmp_path)
    text = beam(drop=("end",), mesh='"meshes/helix.msh"', start="[1, 0, 0]")
    text += beam(drop=("end",), name='"b"', mesh='"other.msh"', start="[1, 0, 0]")
    text += SUPPORT + SUPPORT.replace('"arm"', '"b"')
    scene = load_scene(write(tmp_path / "scenes", text))
    assert scene.beams[0].mesh == (tmp_path / "scenes" / "meshes" / "helix.msh").resolve()
    assert scene.beams[1].mesh == (tmp_path / "other.msh").resolve()
    assert scene.beams[0].end is None and scene.beams[0].arc is None


def test_missing_mesh_names_beam(tmp_path: Path) -> None:
    path = write(tmp_path, beam(drop=("end",), mesh='"nowhere.msh"'))
    with pytest.raises(SceneError, match=r"\[\[beam\]\] 'arm': mesh file 'nowhere.msh' not found"):
        load_scene(path)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[[beam]]\nname = \n", ":2:8: invalid TOML: Invalid value"),
        ('[[beam]]\nname = "a"\nname = "b"\n', ":3:11: invalid TOML: Cannot overwrite a value"),
        ("[solver]\ndegree = [1,\n  2", ":3:4: invalid TOML: Unclosed array (at end of document)"),
        ('# \xe9\n[[beam]]\nname = "\xff"\n', None),
    ],
    ids=["value", "duplicate-key", "unclosed", "not-utf8"],
)
def test_malformed_toml(tmp_path: Path, text: str, expected: str | None) -> None:
    path = tmp_path / "scene.toml"
    if expected is None:  # Latin-1 bytes: the 0xff on line 3, column 9
        path.write_bytes(text.encode("latin-1"))
        expected = ":1:3: invalid TOML: not UTF-8"
    else:
        path.write_text(text)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(info.value).startswith(str(path) + expected)
    assert "\n" not in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match=r"absent\.toml: cannot read"):
        load_scene(tmp_path / "absent.toml")


def test_parse_scene_source_and_type() -> None:
    with pytest.raises(SceneError, match=r"^my scene: a scene needs at least one \[\[beam\]\]"):
        parse_scene({}, source="my scene")


ARC = "direction = [1, 0, 0], axis = [0, 0, 1]"
P = r"scene\.toml:\d+: "
B = P + r"\[\[beam\]\] 'arm': "
RECT = '{shape = "rectangle", width = 2, height = 1}'

ERRORS = [
    # top level
    pytest.param(
        "[contact]\n" + beam(),
        P + r"unknown table 'contact' \(allowed: solver, beam, support, load, joint\)",
        id="unknown-table",
    ),
    pytest.param("", r"scene\.toml: a scene needs at least one \[\[beam\]\]", id="no-beam"),
    pytest.param(
        "[beam]\nname = 'arm'\n", P + r"'beam' must be an array of tables", id="beam-table"
    ),
    pytest.param(
        "solver = 3\n" + beam(), P + r"'solver' must be a table, got integer", id="solver"
    ),
    # [solver]
    pytest.param(
        "[solver]\ndegree = 4\n" + beam(),
        P + r"\[solver\]: 'degree' must be between 1 and 3",
        id="degree",
    ),
    pytest.param(
        "[solver]\nsteps = 0\n" + beam(), P + r"\[solver\]: 'steps' must be >= 1", id="steps"
    ),
    pytest.param("[solver]\nmax_cuts = -1\n" + beam(), r"'max_cuts' must be >= 0", id="max_cuts"),
    pytest.param(
        "[solver]\nmax_iterations = 2.0\n" + beam(),
        r"'max_iterations' must be an integer, got float",
        id="int-type",
    ),
    pytest.param("[solver]\nrtol = 0\n" + beam(), r"\[solver\]: 'rtol' must be > 0", id="rtol"),
    pytest.param(
        "[solver]\nstep_rtol = -0.1\n" + beam(),
        r"\[solver\]: 'step_rtol' must be >= 0, got -0.1",
        id="step_rtol-negative",
    ),
    pytest.param(
        "[solver]\nstep_rtol = 1\n" + beam(),
        r"\[solver\]: 'step_rtol' must be below 1, got 1",
        id="step_rtol-one",
    ),
    pytest.param(
        "[solver]\nstol = true\n" + beam(),
        r"'stol' must be a number, got boolean",
        id="bool-number",
    ),
    pytest.param(
        "[solver]\nsteps = 2\ntheta = 1\n" + beam(),
        r"\[solver\]: unknown key 'theta' \(allowed: degree, formulation, linear_solver",
        id="solver-key",
    ),
    # [[beam]] keys and basic types
    pytest.param(beam(EAA="1"), B + r"unknown key 'EAA' \(allowed: .*EA, .*\)", id="unknown-key"),
    pytest.param(beam(drop=("elements",)), B + r"missing required key 'elements'", id="missing"),
    pytest.param(
        beam(drop=("name", "elements")),
        P + r"\[\[beam\]\] #1: missing required keys "
        r"'name', 'elements'",
        id="missing-2",
    ),
    pytest.param(beam(name='""'), P + r"\[\[beam\]\] #1: 'name' must not be empty", id="empty"),
    pytest.param(beam(name="3"), r"#1: 'name' must be a string, got integer", id="name-type"),
    pytest.param(beam() + beam(), P + r"\[\[beam\]\] #2: duplicate beam name 'arm'", id="dup"),
    pytest.param(beam(elements="0"), B + r"'elements' must be >= 1", id="elements"),
    pytest.param(
        beam(elements='"4"'), B + r"'elements' must be an integer, got string", id="elements-type"
    ),
    pytest.param(
        beam(start="[0, 0]"),
        B + r"'start' must be a list of 3 numbers, got 2 entries",
        id="vector-length",
    ),
    pytest.param(
        beam(start="0"), B + r"'start' must be a list of 3 numbers, got integer", id="vector-type"
    ),
    pytest.param(
        beam(start="[0, '1', 0]"),
        B + r"'start\[1\]' must be a number, got string",
        id="vector-entry",
    ),
    pytest.param(
        beam(force_per_length="[0, nan, 0]"),
        B + r"'force_per_length\[1\]' must be finite",
        id="nan",
    ),
    pytest.param(beam(EA="inf"), B + r"'EA' must be finite", id="inf"),
    # geometry
    pytest.param(
        beam(drop=("end",)),
        B + r"give exactly one of 'end', 'arc', 'mesh' \(got none\)",
        id="no-geometry",
    ),
    pytest.param(
        beam(mesh='"a.msh"'), B + r"give exactly one of .*\(got 'end', 'mesh'\)", id="two-geom"
    ),
    pytest.param(beam(end="[0, 0, 0]"), B + r"'end' equals 'start'", id="zero-length"),
    pytest.param(beam(normal="[0, 0, 0]"), B + r"'normal' must be non-zero", id="normal-zero"),
    pytest.param(beam(normal="[-2, 0, 0]"), B + r"'normal' is parallel to the beam", id="normal"),
    pytest.param(
        beam(drop=("end",), arc="1"), B + r"'arc' must be a table, got integer", id="arc-type"
    ),
    pytest.param(
        beam(drop=("end",), arc=f"{{radius = 0, angle = 1, {ARC}}}"),
        B[:-2] + r" arc: 'radius' must be > 0",
        id="radius",
    ),
    pytest.param(
        beam(drop=("end",), arc=f"{{radius = 1, angle = -10, {ARC}}}"),
        r"arc: 'angle' must be > 0",
        id="angle-negative",
    ),
    pytest.param(
        beam(drop=("end",), arc=f"{{radius = 1, angle = 3601, {ARC}}}"),
        r"arc: 'angle' must be <= 3600",
        id="angle-large",
    ),
    pytest.param(
        beam(drop=("end",), arc="{radius = 1, angle = 9, direction = [1, 0, 0]}"),
        r"arc: missing required key 'axis'",
        id="arc-missing",
    ),
    pytest.param(
        beam(drop=("end",), arc=f"{{radius = 1, angle = 9, turns = 1, {ARC}}}"),
        r"arc: unknown key 'turns' \(allowed: angle, axis, direction, radius\)",
        id="arc-key",
    ),
    pytest.param(
        beam(drop=("end",), arc="{radius = 1, angle = 9, direction = [0, 0, 0], axis = [0, 0, 1]}"),
        r"arc: 'direction' must be non-zero",
        id="direction-zero",
    ),
    pytest.param(
        beam(drop=("end",), arc="{radius = 1, angle = 9, direction = [0, 0, 3], axis = [0, 0, 1]}"),
        r"arc: 'direction' is parallel to 'axis'",
        id="direction-parallel",
    ),
    pytest.param(
        beam(
            drop=("end",), arc="{radius = 1, angle = 9, direction = [1, 0, 1e-6], axis = [0, 0, 1]}"
        ),
        r"arc: 'direction' must be orthogonal to 'axis'",
        id="direction-orthogonal",
    ),
    # direct stiffness
    pytest.param(beam(GA1="1"), B + r"give 'GA' or 'GA1', not both", id="GA-GA1"),
    pytest.param(beam(EI2="1"), B + r"give 'EI' or 'EI2', not both", id="EI-EI2"),
    pytest.param(beam(drop=("GJ",)), B + r"missing stiffness 'GJ'", id="GJ-missing"),
    pytest.param(beam(drop=("GA",), GA1="1"), B + r"missing stiffness 'GA2'", id="GA2-missing"),
    pytest.param(
        beam(drop=("EA", "GA", "GJ", "EI")), B + r"missing stiffness 'EA', 'GA1'", id="no-stiffness"
    ),
    pytest.param(beam(EA="-1"), B + r"'EA' must be > 0, got -1", id="EA-negative"),
    pytest.param(beam(GJ="0"), B + r"'GJ' must be > 0", id="GJ-zero"),
    pytest.param(
        beam(E="1"),
        B + r"mixes direct stiffnesses \(EA, GA, GJ, EI\) with material keys "
        r"\(E\)",
        id="mixed",
    ),
    # material stiffness
    pytest.param(material_beam(RECT, E=None), B + r"missing required key 'E'", id="E-missing"),
    pytest.param(material_beam(RECT, E="0"), B + r"'E' must be > 0", id="E-zero"),
    pytest.param(material_beam(RECT, G=None), B + r"give exactly one of 'G' and 'nu'", id="no-G"),
    pytest.param(material_beam(RECT, nu="0.3"), B + r"give exactly one of 'G' and 'nu'", id="G-nu"),
    pytest.param(
        material_beam(RECT, G=None, nu="0.5"), B + r"'nu' must be in \(-1, 0.5\)", id="nu-high"
    ),
    pytest.param(
        material_beam(RECT, G=None, nu="-1"), B + r"'nu' must be in \(-1, 0.5\)", id="nu-low"
    ),
    pytest.param(
        material_beam(RECT, shear_factor="0"), B + r"'shear_factor' must be > 0", id="shear-factor"
    ),
    pytest.param(material_beam(None), B + r"missing required key 'section'", id="section-missing"),
    pytest.param(
        material_beam('"rectangle"'),
        B + r"'section' must be a table, got string",
        id="section-type",
    ),
    pytest.param(
        material_beam('{shape = "hexagon"}'),
        B[:-2] + r" section: 'shape' must be one of "
        r"'rectangle', 'circle', 'tube', got 'hexagon'",
        id="shape",
    ),
    pytest.param(
        material_beam("{radius = 1}"), r"section: missing required key 'shape'", id="shape-missing"
    ),
    pytest.param(
        material_beam('{shape = "circle", radius = 1, width = 2}'),
        r"section: unknown key 'width' \(allowed: radius, shape\)",
        id="section-key",
    ),
    pytest.param(
        material_beam('{shape = "rectangle", width = 2}'),
        r"section: missing required key 'height'",
        id="height-missing",
    ),
    pytest.param(
        material_beam('{shape = "rectangle", width = 2, height = -1}'),
        r"section: 'height' must be > 0",
        id="height",
    ),
    pytest.param(
        material_beam('{shape = "tube", outer_radius = 1, inner_radius = -0.1}'),
        r"section: 'inner_radius' must be >= 0",
        id="inner-negative",
    ),
    pytest.param(
        material_beam('{shape = "tube", outer_radius = 1, inner_radius = 1}'),
        r"section: 'inner_radius' must be < 'outer_radius'",
        id="inner-large",
    ),
    # [[support]]
    pytest.param(
        beam() + '[[support]]\nbeam = "leg"\nat = "start"\nkind = "clamp"\n',
        P + r"\[\[support\]\] #1: 'beam' 'leg' is not defined \(beams: 'arm'\)",
        id="support-beam",
    ),
    pytest.param(
        beam() + SUPPORT.replace("start", "middle"),
        r"#1: 'at' must be one of 'start', 'end', got 'middle'",
        id="support-at",
    ),
    pytest.param(
        beam() + SUPPORT.replace("clamp", "hinge"),
        r"#1: 'kind' must be one of 'clamp', 'pivot'",
        id="kind",
    ),
    pytest.param(
        beam() + '[[support]]\nbeam = "arm"\nkind = "clamp"\n',
        r"\[\[support\]\] #1: missing required key 'at'",
        id="support-missing",
    ),
    pytest.param(
        beam() + SUPPORT + "gap = 1\n",
        r"\[\[support\]\] #1: unknown key 'gap' \(allowed: at, axis, beam, kind, stiffness\)",
        id="support-key",
    ),
    pytest.param(
        beam() + SUPPORT + "axis = [0, 0, 1]\n",
        r"'axis' is not allowed for a clamp",
        id="clamp-axis",
    ),
    pytest.param(
        beam() + SUPPORT + "stiffness = 1\n",
        r"'stiffness' is not allowed for a clamp",
        id="clamp-stiffness",
    ),
    pytest.param(
        beam() + PIVOT.replace("axis = [0, 0, 2]\n", ""),
        r"#1: missing required key 'axis'",
        id="pivot-axis",
    ),
    pytest.param(
        beam() + PIVOT.replace("[0, 0, 2]", "[0, 0, 0]"),
        r"#1: 'axis' must be non-zero",
        id="pivot-axis-zero",
    ),
    pytest.param(
        beam() + PIVOT + "stiffness = -1\n", r"#1: 'stiffness' must be >= 0", id="pivot-stiffness"
    ),
    pytest.param(
        beam() + SUPPORT + PIVOT.replace("end", "start"),
        P + r"\[\[support\]\] #2: beam 'arm' already has a support at its start",
        id="support-twice",
    ),
    pytest.param(
        "support = 1\n" + beam(), P + r"'support' must be an array of tables", id="support-type"
    ),
    # [[load]]
    pytest.param(
        beam() + '[[load]]\nbeam = "leg"\nat = "end"\n',
        P + r"\[\[load\]\] #1: 'beam' 'leg' is not defined",
        id="load-beam",
    ),
    pytest.param(
        beam() + '[[load]]\nbeam = "arm"\n',
        r"\[\[load\]\] #1: missing required key 'at'",
        id="load-missing",
    ),
    pytest.param(
        beam() + LOAD + "torque = [0, 0, 1]\n",
        r"\[\[load\]\] #1: unknown key 'torque' \(allowed: at, beam, force, moment, "
        r"moment_type\)",
        id="load-key",
    ),
    pytest.param(
        beam() + LOAD + "force = [1, 2, 3, 4]\n",
        r"#1: 'force' must be a list of 3 numbers, got 4 entries",
        id="load-force",
    ),
    pytest.param(
        beam() + LOAD + "moment = [0, 0, inf]\n",
        r"#1: 'moment\[2\]' must be finite",
        id="load-moment",
    ),
    pytest.param(
        beam() + LOAD + "moment_type = 'spatial'\n",
        r"'moment_type' must be one of 'dead', 'follower', got 'spatial'",
        id="moment-type",
    ),
    pytest.param(
        beam() + LOAD.replace('"end"', "1"),
        r"'at' must be a string, got integer",
        id="load-at-type",
    ),
    # [[joint]] tables
    pytest.param(
        "[joint]\nkind = 'rigid'\n" + CHAIN,
        P + r"'joint' must be an array of tables \[\[joint\]\]",
        id="joint-type",
    ),
    pytest.param(
        CHAIN + joint(name='"elbow"', gap="1"),
        J + r"'elbow': unknown key 'gap' \(allowed: axial_stiffness, axis, axis_frame, child, "
        r"kind, law, max_slide, name, parent, rotational_stiffness, stiffness\)",
        id="joint-key",
    ),
    pytest.param(
        CHAIN + joint(kind=None), J + r"#1: missing required key 'kind'", id="joint-no-kind"
    ),
    pytest.param(
        CHAIN + joint(parent=None, child=None),
        J + r"#1: missing required keys 'parent', 'child'",
        id="joint-no-beams",
    ),
    pytest.param(
        CHAIN + joint(kind='"hinge"'),
        J + r"#1: 'kind' must be one of 'revolute', 'prismatic', 'cylindrical', 'rigid', "
        r"'spherical', got 'hinge'",
        id="joint-kind",
    ),
    pytest.param(
        CHAIN + joint(parent="c"),
        J + r"#1: 'parent' 'c' is not defined \(beams: 'a', 'b'\)",
        id="joint-parent",
    ),
    pytest.param(
        CHAIN + joint(child="c", name='"knee"'),
        J + r"'knee': 'child' 'c' is not defined \(beams: 'a', 'b'\)",
        id="joint-child",
    ),
    pytest.param(
        CHAIN + joint(child="a"),
        J + r"#1: 'parent' and 'child' are the same beam 'a'",
        id="joint-self",
    ),
    pytest.param(
        CHAIN + joint().replace('"a"', "3"),
        J + r"#1: 'parent' must be a string, got integer",
        id="j-parent",
    ),
    pytest.param(CHAIN + joint(name='" "'), J + r"#1: 'name' must not be empty", id="joint-name"),
    *(
        pytest.param(
            CHAIN + joint(kind=f'"{kind}"', axis=None),
            J + r"#1: missing required key 'axis'",
            id=f"{kind}-no-axis",
        )
        for kind in ("revolute", "prismatic", "cylindrical")
    ),
    *(
        pytest.param(
            CHAIN + joint(kind=f'"{kind}"'),
            J + rf"#1: 'axis' is not allowed for a {kind} joint \(revolute, prismatic, "
            r"cylindrical only\)",
            id=f"{kind}-axis",
        )
        for kind in ("rigid", "spherical")
    ),
    pytest.param(
        CHAIN + joint(kind='"rigid"', axis=None, stiffness="1"),
        J + r"#1: 'stiffness' is not allowed for a rigid joint \(revolute, prismatic, spherical "
        r"only\)",
        id="rigid-stiffness",
    ),
    pytest.param(
        CHAIN + joint(kind='"cylindrical"', stiffness="1"),
        J + r"#1: 'stiffness' is not allowed for a cylindrical joint \(revolute, prismatic, "
        r"spherical only; use 'rotational_stiffness' and 'axial_stiffness'\)",
        id="cylindrical-stiffness",
    ),
    pytest.param(
        CHAIN + joint(kind='"prismatic"', law='"sine"'),
        J + r"#1: 'law' is not allowed for a prismatic joint \(revolute, cylindrical only\)",
        id="prismatic-law",
    ),
    pytest.param(
        CHAIN + joint(kind='"spherical"', axis=None, law='"linear"'),
        r"'law' is not allowed for a spherical joint",
        id="spherical-law",
    ),
    *(
        pytest.param(
            CHAIN + joint(**{key: "1"}),
            J + rf"#1: '{key}' is not allowed for a revolute joint \({kinds} only\)",
            id=f"revolute-{key}",
        )
        for key, kinds in (
            ("rotational_stiffness", "cylindrical"),
            ("axial_stiffness", "cylindrical"),
            ("axis_frame", "prismatic, cylindrical"),
            ("max_slide", "prismatic, cylindrical"),
        )
    ),
    pytest.param(
        CHAIN + joint(kind='"prismatic"', rotational_stiffness="1"),
        r"'rotational_stiffness' is not allowed for a prismatic joint \(cylindrical only\)",
        id="prismatic-rotational",
    ),
    pytest.param(
        CHAIN + joint(axis="[0, 0, 0]"), J + r"#1: 'axis' must be non-zero", id="joint-axis-zero"
    ),
    pytest.param(
        CHAIN + joint(axis="[0, 1]"),
        J + r"#1: 'axis' must be a list of 3 numbers, got 2 entries",
        id="joint-axis-length",
    ),
    pytest.param(
        CHAIN + joint(stiffness="-1"), J + r"#1: 'stiffness' must be >= 0, got -1", id="j-stiff"
    ),
    *(
        pytest.param(
            CHAIN + joint(kind='"cylindrical"', **{key: "-2"}),
            J + rf"#1: '{key}' must be >= 0, got -2",
            id=f"joint-{key}",
        )
        for key in ("rotational_stiffness", "axial_stiffness")
    ),
    pytest.param(
        CHAIN + joint(kind='"prismatic"', max_slide="0"),
        J + r"#1: 'max_slide' must be > 0, got 0",
        id="max-slide",
    ),
    pytest.param(
        CHAIN + joint(law='"cosine"'),
        J + r"#1: 'law' must be one of 'sine', 'linear', got 'cosine'",
        id="joint-law",
    ),
    pytest.param(
        CHAIN + joint(kind='"cylindrical"', axis_frame='"child"'),
        J + r"#1: 'axis_frame' must be one of 'parent', 'global', got 'child'",
        id="axis-frame",
    ),
    # joints, scene level
    pytest.param(
        beams("a", "b", "c") + clamp("a") + joint(name='"j"') + joint("b", "c", name='"j"'),
        J + r"#2: duplicate joint name 'j'$",
        id="joint-duplicate",
    ),
    pytest.param(
        beams("a", "b", "c") + clamp("a") + joint("a", "b", name='"a-c"') + joint("a", "c"),
        J + r"#2: duplicate joint name 'a-c' \(the default name; give a 'name'\)",
        id="joint-duplicate-default",
    ),
    pytest.param(
        beams("a", "b", "c")
        + clamp("a")
        + joint("a", "c", name='"j1"')
        + joint("b", "c", name='"j2"'),
        J + r"'j2': beam 'c' is already the child of joint 'j1' \(a beam's start can be joined "
        r"to only one parent\)",
        id="two-parents",
    ),
    pytest.param(
        beams("a", "b", "c") + clamp("a") + joint("a", "c") + joint("a", "c", name='"again"'),
        J + r"'again': beam 'c' is already the child of joint 'a-c'",
        id="joined-twice",
    ),
    pytest.param(
        beams("a", "b") + clamp("a") + joint("a", "b") + joint("b", "a"),
        P + r"joints form a cycle: a -> b -> a \(joints 'a-b', 'b-a'\)",
        id="cycle-2",
    ),
    pytest.param(
        beams("a", "b", "c", "d")
        + clamp("a")
        + joint("d", "b")
        + joint("c", "d")
        + joint("b", "c")
        + joint("a", "c", name='"x"'),  # rejected first: c is already the child of b
        J + r"'x': beam 'c' is already the child of joint 'b-c'",
        id="cycle-and-two-parents",
    ),
    pytest.param(
        beams("a", "b", "c", "d")
        + clamp("a")
        + joint("d", "b")
        + joint("c", "d")
        + joint("b", "c"),
        P + r"joints form a cycle: b -> c -> d -> b \(joints 'b-c', 'c-d', 'd-b'\)",
        id="cycle-3",
    ),
    pytest.param(
        beams("a", "b", "c") + clamp("c") + joint("a", "b"),
        P + r"beams 'a', 'b' have no support: they would move as a rigid body$",
        id="chain-no-support",
    ),
    pytest.param(
        beams("a", "b", "free") + clamp("a") + joint(),
        P + r"beam 'free' has no support: it would move as a rigid body$",
        id="free-beam",
    ),
    pytest.param(beam(), P + r"beam 'arm' has no support", id="no-support"),
]


@pytest.mark.parametrize(("text", "match"), ERRORS)
def test_errors(tmp_path: Path, text: str, match: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(SceneError, match=match) as info:
        load_scene(path)
    assert re.match(rf"{re.escape(str(path))}:(\d+: |\s)", str(info.value))


def test_parse_scene_rejects_python_values() -> None:
    data = {"name": "b", "elements": 2, "end": (1, 0, 0), "EA": 1, "GA": 1, "GJ": 1, "EI": 1}
    assert parse_scene({"beam": [data], "support": [CLAMP_B]}).beams[0].end == (1.0, 0.0, 0.0)
    with pytest.raises(SceneError, match=r"'EA' must be finite"):
        parse_scene({"beam": [data | {"EA": 10**400}]})
    with pytest.raises(SceneError, match=r"'EA' must be finite"):
        parse_scene({"beam": [data | {"EA": float("nan")}]})
    with pytest.raises(SceneError, match=r"'elements' must be an integer, got boolean"):
        parse_scene({"beam": [data | {"elements": True}]})


# A joint of each kind between a (clamped at its start) and b: keys -> expected joint.
JOINTS = [
    pytest.param(
        {"name": '"elbow"', "stiffness": "2", "law": '"linear"', "axis": "[0, 0, 2]"},
        Joint("elbow", "revolute", "a", "b", axis=(0, 0, 1.0), stiffness=2.0, law="linear"),
        id="revolute",
    ),
    pytest.param(
        {"axis": "[0, 3, -4]"},
        Joint("a-b", "revolute", "a", "b", axis=(0, 0.6, -0.8)),
        id="revolute-defaults",
    ),
    pytest.param(
        {
            "kind": '"prismatic"',
            "axis": "[-2, 0, 0]",
            "stiffness": "1.5",
            "axis_frame": '"global"',
            "max_slide": "0.25",
        },
        Joint(
            "a-b",
            "prismatic",
            "a",
            "b",
            axis=(-1.0, 0, 0),
            stiffness=1.5,
            axis_frame="global",
            max_slide=0.25,
        ),
        id="prismatic",
    ),
    pytest.param(
        {"kind": '"prismatic"', "axis": "[1, 0, 0]", "stiffness": "0"},
        Joint("a-b", "prismatic", "a", "b", axis=(1.0, 0, 0)),
        id="prismatic-defaults",
    ),
    pytest.param(
        {
            "name": '"sleeve"',
            "kind": '"cylindrical"',
            "axis": "[0, 0, 5]",
            "law": '"linear"',
            "rotational_stiffness": "3",
            "axial_stiffness": "4",
            "axis_frame": '"parent"',
            "max_slide": "2",
        },
        Joint(
            "sleeve",
            "cylindrical",
            "a",
            "b",
            axis=(0, 0, 1.0),
            law="linear",
            rotational_stiffness=3.0,
            axial_stiffness=4.0,
            max_slide=2.0,
        ),
        id="cylindrical",
    ),
    pytest.param(
        {"kind": '"cylindrical"', "axis": "[1, 1, 0]"},
        Joint("a-b", "cylindrical", "a", "b", axis=(math.sqrt(0.5), math.sqrt(0.5), 0)),
        id="cylindrical-defaults",
    ),
    pytest.param(
        {"kind": '"rigid"', "axis": None, "name": '"weld"'},
        Joint("weld", "rigid", "a", "b"),
        id="rigid",
    ),
    pytest.param(
        {"kind": '"spherical"', "axis": None, "stiffness": "7"},
        Joint("a-b", "spherical", "a", "b", stiffness=7.0),
        id="spherical",
    ),
    pytest.param(
        {"kind": '"spherical"', "axis": None},
        Joint("a-b", "spherical", "a", "b"),
        id="spherical-defaults",
    ),
]


@pytest.mark.parametrize(("keys", "expected"), JOINTS)
def test_joint_of_each_kind(tmp_path: Path, keys: dict[str, str | None], expected: Joint) -> None:
    scene = load_scene(write(tmp_path, CHAIN + joint(**keys)))
    (parsed,) = scene.joints
    assert parsed.axis == pytest.approx(expected.axis)
    assert parsed == Joint(**(vars(expected) | {"axis": parsed.axis}))
    if parsed.axis is not None:
        assert math.fsum(x * x for x in parsed.axis) == pytest.approx(1.0)
    numbers = (parsed.stiffness, parsed.rotational_stiffness, parsed.axial_stiffness)
    assert all(type(x) is float for x in (*(parsed.axis or ()), *numbers))
    assert parsed.max_slide is None or type(parsed.max_slide) is float
    assert [b.name for b in scene.beams] == ["a", "b"]


def test_joint_chain_keeps_order_and_defaults(tmp_path: Path) -> None:
    text = (
        beams("a", "b", "c")
        + clamp("a")
        + LOAD.replace('"arm"', '"c"')
        + joint("b", "c", kind='"rigid"', axis=None)
        + joint(name='"shoulder"')
    )
    scene = load_scene(write(tmp_path, text))
    assert scene.joints == (
        Joint("b-c", "rigid", "b", "c"),
        Joint("shoulder", "revolute", "a", "b", axis=(0, 0, 1.0)),
    )
    assert scene.joints[1].law == "sine" and scene.joints[1].axis_frame == "parent"
    assert scene.joints[1].stiffness == 0.0 and scene.joints[1].max_slide is None


def test_joint_tree_and_supports_at_joined_ends(tmp_path: Path) -> None:
    # Two children at a's end; supports at a joined end are allowed: at the end of the
    # parent a, at the start of the child c. Along x: a, b, d, e; c goes up from a's end.
    text = (
        beams("a", "b", "d", "e")
        + beam(name='"c"', start="[1, 0, 0]", end="[1, 1, 0]")
        + clamp("a", "end")
        + clamp("c", "start")
        + clamp("e", "end")
        + joint("a", "b")
        + joint("a", "c", kind='"spherical"', axis=None)
        + joint("b", "d", name="'hidden'", kind='"rigid"', axis=None)
        + joint("d", "e", kind='"prismatic"')
    )
    scene = load_scene(write(tmp_path, text))
    assert [(j.name, j.parent, j.child) for j in scene.joints] == [
        ("a-b", "a", "b"),
        ("a-c", "a", "c"),
        ("hidden", "b", "d"),
        ("d-e", "d", "e"),
    ]
    assert len(scene.supports) == 3


def test_separate_supported_components(tmp_path: Path) -> None:
    text = beams("a", "b", "c") + clamp("a") + clamp("c", "end") + joint()
    scene = load_scene(write(tmp_path, text))
    assert [j.name for j in scene.joints] == ["a-b"]


def test_joint_errors_in_parse_scene() -> None:
    data = {"name": "a", "elements": 1, "end": [1, 0, 0], "EA": 1, "GA": 1, "GJ": 1, "EI": 1}
    scene = {
        "beam": [data, data | {"name": "b", "start": [1, 0, 0], "end": [2, 0, 0]}],
        "support": [{"beam": "a", "at": "start", "kind": "clamp"}],
    }
    rigid = {"kind": "rigid", "parent": "a", "child": "b"}
    assert parse_scene(scene | {"joint": [rigid]}).joints == (Joint("a-b", "rigid", "a", "b"),)
    with pytest.raises(SceneError, match=r"^s: \[\[joint\]\] #1: 'child' must be a string"):
        parse_scene(scene | {"joint": [rigid | {"child": True}]}, source="s")
    with pytest.raises(SceneError, match=r"^s: beams 'a', 'b' have no support"):
        parse_scene(scene | {"support": [], "joint": [rigid]}, source="s")


# --------------------------------------------------------------------------------------------
# Positions: every message says where in the file. "#<" marks the line it must name.
# --------------------------------------------------------------------------------------------

# Lines 1-3 [solver]; 4-11 beam a; 12-20 beam b; 21-24 the clamp; 25-30 the joint.
TWO = (
    "[solver]\ndegree = 2\n\n"
    + beam(name='"a"')
    + beam(name='"b"', start="[1, 0, 0]", end="[2, 0, 0]")
    + clamp("a")
    + joint("a", "b", name='"elbow"')
)
DIRECT = "EA = 10\nGA = 5\nGJ = 2\nEI = 3\n"
PIVOT_B = '[[support]]\nbeam = "b"\nat = "start"\nkind = "pivot"\naxis = [0, 0, 1]\n'


def helix_tangent() -> list[float]:
    """The start tangent of the helix in meshes/helix.msh, as the spline computes it."""
    from fenicsbeam.centreline import centreline

    helix = Beam("h", 1, (1.0, 0.0, 0.0), Section(1, 1, 1, 1, 1, 1), mesh=MESHES / "helix.msh")
    return centreline(helix).tangent(0.0)[0].tolist()


def mark(text: str, old: str, new: str, count: int = 1) -> str:
    """Replace ``old`` by ``new`` (``count`` times) and check it happened."""
    assert old in text, old
    return text.replace(old, new, count)


POSITIONS = [
    pytest.param(
        mark(TWO, 'name = "b"\n', 'name = "b"\nEAA = 3 #<\n'),
        r"\[\[beam\]\] 'b': unknown key 'EAA'",
        id="unknown-key",
    ),
    pytest.param(
        mark(TWO, "EA = 10\n", "EA = -1 #<\n"),
        r"\[\[beam\]\] 'a': 'EA' must be > 0, got -1",
        id="negative",
    ),
    pytest.param(
        mark(TWO, "GJ = 2\n", "GJ = true #<\n"),
        r"\[\[beam\]\] 'a': 'GJ' must be a number, got boolean",
        id="boolean",
    ),
    pytest.param(
        mark(TWO, "EI = 3\n", "EI = '3' #<\n"),
        r"\[\[beam\]\] 'a': 'EI' must be a number, got string",
        id="string",
    ),
    pytest.param(
        mark(TWO, "end = [1, 0, 0]", "end = [\n  1,\n  nan, #<\n  0,\n]"),
        r"\[\[beam\]\] 'a': 'end\[1\]' must be finite, got nan",
        id="nan-entry",
    ),
    pytest.param(
        mark(TWO, "end = [2, 0, 0]", "end = [2, 0, -inf] #<"),
        r"\[\[beam\]\] 'b': 'end\[2\]' must be finite, got -inf",
        id="inf-entry",
    ),
    pytest.param(
        mark(TWO, "end = [2, 0, 0]", "end = [2, 0] #<"),
        r"\[\[beam\]\] 'b': 'end' must be a list of 3 numbers, got 2 entries",
        id="short-vector",
    ),
    pytest.param(
        mark(mark(TWO, "elements = 4\n", ""), "[[beam]]", "[[beam]] #<"),
        r"\[\[beam\]\] 'a': missing required key 'elements'",
        id="missing-key",
    ),
    pytest.param(
        mark(TWO, 'name = "b"\n', 'name = "a" #<\n'),
        r"\[\[beam\]\] #2: duplicate beam name 'a'",
        id="duplicate-name",
    ),
    pytest.param(
        mark(TWO, "degree = 2", "degree = 2.0 #<"),
        r"\[solver\]: 'degree' must be an integer, got float",
        id="solver",
    ),
    pytest.param(
        mark(TWO, "[solver]", "[contact] #<\n[solver]"), r"unknown table 'contact'", id="table"
    ),
    pytest.param(
        mark(
            TWO,
            "end = [2, 0, 0]\n",
            "arc = {radius = 1, angle = 30, direction = [\n  1, 0, 0], axis = [0, 0, 0]} #<\n",
        ),
        r"\[\[beam\]\] 'b' arc: 'axis' must be non-zero",
        id="arc-inline-second-line",
    ),
    pytest.param(
        mark(
            TWO,
            "end = [2, 0, 0]\n",
            "arc = { radius = inf, angle = 30, direction = [1, 0, 0], axis = [0, 0, 1] } #<\n",
        ),
        r"\[\[beam\]\] 'b' arc: 'radius' must be finite, got inf",
        id="arc-inf",
    ),
    pytest.param(
        mark(
            TWO,
            "end = [2, 0, 0]\nEA = 10",
            "normal = [2, 0, 0] #<\narc = {radius = 1, angle = 30, "
            "direction = [1, 0, 0], axis = [0, 0, 1]}\nEA = 10",
        ),
        r"\[\[beam\]\] 'b': 'normal' is parallel to the arc's start tangent 'direction'",
        id="normal-arc",
    ),
    pytest.param(
        mark(TWO, DIRECT, 'E = 1e3\nG = 4e2\nsection = {shape = "circle", radius = -2} #<\n'),
        r"\[\[beam\]\] 'a' section: 'radius' must be > 0, got -2",
        id="section-inline",
    ),
    pytest.param(
        mark(
            TWO[: TWO.rindex(DIRECT)] + TWO[TWO.rindex(DIRECT) + len(DIRECT) :],
            "[[support]]",
            'E = 1e3\nnu = 0.3\n[beam.section]\nshape = "tube"\nouter_radius = 1\n'
            "inner_radius = 'thick' #<\n[[support]]",
        ),
        r"\[\[beam\]\] 'b' section: 'inner_radius' must be a number, got string",
        id="section-subtable",
    ),
    pytest.param(
        mark(mark(TWO, "start = [1, 0, 0]", "start = [1.5, 0, 0]"), "[[joint]]", "[[joint]] #<"),
        r"\[\[joint\]\] 'elbow': the end of 'a' and the start of 'b' are 0\.5 apart; they must "
        r"coincide",
        id="joint-gap",
    ),
    pytest.param(
        mark(TWO + joint("b", "a"), "[[joint]]\nkind", "[[joint]] #<\nkind", 2).replace(
            "[[joint]] #<", "[[joint]]", 1
        ),
        r"joints form a cycle: a -> b -> a \(joints 'elbow', 'b-a'\)",
        id="cycle",
    ),
    pytest.param(
        mark(mark(TWO, clamp("a"), ""), "[[beam]]", "[[beam]] #<"),
        r"beams 'a', 'b' have no support: they would move as a rigid body",
        id="no-support",
    ),
    pytest.param(
        TWO.replace('kind = "revolute"', 'kind = "hinge" #<'),
        r"\[\[joint\]\] 'elbow': 'kind' must be one of 'revolute', 'prismatic', 'cylindrical', "
        r"'rigid', 'spherical', got 'hinge'",
        id="joint-kind",
    ),
    pytest.param(
        TWO
        + beam(name='"c"', start="[1, 0, 0]", end="[1, 1, 0]")
        + joint("b", "c")
        + joint("a", "c", name='"again"').replace('child = "c"', 'child = "c" #<'),
        r"\[\[joint\]\] 'again': beam 'c' is already the child of joint 'b-c'",
        id="two-parents",
    ),
    pytest.param(
        TWO + "joint = 3 #<\n",  # a key of the last [[joint]]
        r"\[\[joint\]\] 'elbow': unknown key 'joint'",
        id="key-after-tables",
    ),
    pytest.param(
        mark(TWO, "[[joint]]", PIVOT_B + "stiffness = 3 #<\n[[joint]]"),
        r"\[\[support\]\] #2: a pivot spring at the start of 'b', which is a joint, is not "
        r"supported \(put the spring in the joint instead\)",
        id="pivot-spring-at-joint",
    ),
    pytest.param(
        mark(TWO, "[[joint]]", PIVOT_B + mark(PIVOT_B, "start", "end") + "[[joint]]").replace(
            "axis = [0, 0, 1]\n[[joint]]", "axis = [0, 1, 0] #<\n[[joint]]"
        ),
        r"\[\[support\]\] #3: beam 'b' has pivots with different axes at both ends",
        id="pivot-axes",
    ),
    pytest.param(
        mark(
            TWO,
            "end = [2, 0, 0]\nEA = 10",
            f'mesh = "{MESHES / "helix.msh"}"\nnormal = {helix_tangent()} #<\nEA = 10',
        ),
        r"\[\[beam\]\] 'b': 'normal' is parallel to the tangent \(0\.000398013, 0\.996849, "
        r"0\.0793227\) at the start",
        id="normal-mesh",
    ),
    pytest.param(
        mark(TWO, "end = [2, 0, 0]\nEA = 10", 'mesh = "scene.toml" #<\nEA = 10'),
        r"\[\[beam\]\] 'b': 'mesh': .*scene\.toml: unknown centreline mesh format '\.toml'",
        id="mesh-unreadable",
    ),
    pytest.param(
        "joint = [\n  {kind = 'rigid', parent = 'a', child = 'b'},\n"
        "  {kind = 'rigid', parent = 'b', child = 'a'}, #<\n]\n" + TWO[: TWO.index("[[joint]]")],
        r"joints form a cycle: a -> b -> a \(joints 'a-b', 'b-a'\)",
        id="inline-array-of-tables",
    ),
]


@pytest.mark.parametrize(("text", "match"), POSITIONS)
def test_error_positions(tmp_path: Path, text: str, match: str) -> None:
    path = write(tmp_path, text)
    (line,) = [i for i, s in enumerate(text.splitlines(), start=1) if "#<" in s]
    with pytest.raises(SceneError) as info:
        load_scene(path)
    message = str(info.value)
    assert message.startswith(f"{path}:{line}: "), message
    assert re.search(match, message), message
    assert "\n" not in message


def test_valid_positions_scene_and_locate(tmp_path: Path) -> None:
    scene = load_scene(write(tmp_path, TWO))
    path = tmp_path / "scene.toml"
    assert scene.locate("joint", 0) == f"{path}:25"
    assert scene.locate("beam", 1, "EA") == f"{path}:16"
    assert scene.locate("beam", 1, "normal") == f"{path}:12"  # absent key: its table
    assert scene.locate("solver", "degree") == f"{path}:2"
    assert scene.locate("load", 0) == str(path)
    assert scene == parse_scene(tomllib.loads(TWO), source=str(path))  # lines not compared
    assert parse_scene(tomllib.loads(TWO)).locate("joint", 0) == "<scene>"


def test_parse_scene_messages_have_no_positions() -> None:
    data = tomllib.loads(mark(TWO, "EA = 10\n", "EA = -1\n"))
    with pytest.raises(SceneError, match=r"^s: \[\[beam\]\] 'a': 'EA' must be > 0, got -1$"):
        parse_scene(data, source="s")


def test_scaled_scales_loads_sections_and_springs():
    from fenicsbeam.scene import check_case, scaled

    scene = load_scene(MESHES / "three_link_arm.toml")
    case = scaled(scene, loads=2.0, sections=3.0, springs=0.5)
    check_case(scene, case)  # a case of the scene's problem
    assert case.loads[0].force == tuple(2.0 * c for c in scene.loads[0].force)
    assert case.beams[1].force_per_length == tuple(2.0 * c for c in scene.beams[1].force_per_length)
    assert case.beams[2].section.EI1 == 3.0 * scene.beams[2].section.EI1
    assert case.beams[0].section.GA2 == 3.0 * scene.beams[0].section.GA2
    assert case.joints[1].stiffness == 0.5 * scene.joints[1].stiffness
    assert case.supports[0].stiffness == 0.5 * scene.supports[0].stiffness
    assert scaled(scene) == scene
