"""Scenes shared by the verification tests and benchmarks."""

from __future__ import annotations

from fenicsbeam.scene import Arc, Beam, Load, Scene, Section, SolverOptions, Support

Vector = tuple[float, float, float]

# Bathe-Bolourchi 45-degree bend, the data set of Simo & Vu-Quoc (1986).
BEND_SECTION = Section(
    EA=1e7, GA1=5e6 * 5 / 6, GA2=5e6 * 5 / 6, GJ=833_333.3, EI1=833_333.3, EI2=833_333.3
)


def isotropic(EI: float = 1.0, EA: float = 1e4, GA: float | None = None, GJ: float | None = None):
    return Section(EA=EA, GA1=GA or EA, GA2=GA or EA, GJ=GJ or EI, EI1=EI, EI2=EI)


def cantilever(
    *,
    elements: int,
    degree: int,
    section: Section,
    length: float = 1.0,
    force: Vector = (0.0, 0.0, 0.0),
    moment: Vector = (0.0, 0.0, 0.0),
    moment_type: str = "dead",
    steps: int = 10,
) -> Scene:
    """A straight beam along x from the origin, clamped at its start, loaded at its end."""
    beam = Beam("beam", elements, (0.0, 0.0, 0.0), section, end=(length, 0.0, 0.0))
    return Scene(
        beams=(beam,),
        supports=(Support("beam", "start", "clamp"),),
        loads=(Load("beam", "end", force=force, moment=moment, moment_type=moment_type),),  # type: ignore[arg-type]
        solver=SolverOptions(degree=degree, steps=steps),
    )


def bend45(*, P: float, elements: int = 8, degree: int = 2, steps: int = 12) -> Scene:
    """Bathe & Bolourchi's cantilever 45-degree bend (radius 100), tip force P out of plane."""
    arc = Arc(radius=100.0, angle=45.0, direction=(1.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0))
    return Scene(
        beams=(Beam("bend", elements, (0.0, 0.0, 0.0), BEND_SECTION, arc=arc),),
        supports=(Support("bend", "start", "clamp"),),
        loads=(Load("bend", "end", force=(0.0, 0.0, P)),),
        solver=SolverOptions(degree=degree, steps=steps),
    )


def straight_chain(
    *,
    lengths: list[float],
    elements: int,
    section: Section,
    kinds: list[str],
    axis: Vector | None = (0.0, 0.0, 1.0),
    stiffness: float = 0.0,
    law: str = "sine",
    force: Vector = (0.0, 0.0, 0.0),
    moment: Vector = (0.0, 0.0, 0.0),
    degree: int = 2,
    steps: int = 5,
    **joint_options,
) -> Scene:
    """Beams end to end along x from the origin, the first clamped, the last loaded at its end."""
    from fenicsbeam.scene import Joint

    x = [0.0]
    for length in lengths:
        x.append(x[-1] + length)
    beams = tuple(
        Beam(f"b{i}", elements, (x[i], 0.0, 0.0), section, end=(x[i + 1], 0.0, 0.0))
        for i in range(len(lengths))
    )
    joints = []
    for i, kind in enumerate(kinds):
        options = dict(joint_options)
        if kind in ("revolute", "prismatic", "cylindrical"):
            options["axis"] = axis
        if kind in ("revolute", "prismatic", "spherical"):
            options["stiffness"] = stiffness
        if kind in ("revolute", "cylindrical"):
            options["law"] = law
        joints.append(Joint(f"j{i}", kind, f"b{i}", f"b{i + 1}", **options))  # type: ignore[arg-type]
    return Scene(
        beams=beams,
        joints=tuple(joints),
        supports=(Support("b0", "start", "clamp"),),
        loads=(Load(f"b{len(lengths) - 1}", "end", force=force, moment=moment),),
        solver=SolverOptions(degree=degree, steps=steps),
    )
