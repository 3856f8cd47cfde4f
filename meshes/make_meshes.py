"""Write the example centreline meshes next to this script (numpy only).

* ``helix.msh``: gmsh MSH 4.1 ASCII, 96 two-node line elements on the helix
  r(theta) = (cos theta, sin theta, 0.5 theta / (2 pi)), theta in [0, 4 pi] (radius 1,
  pitch 0.5, 2 turns, axis z), starting at (1, 0, 0).
* ``quarter_circle.xdmf``: XDMF with inline XML data, 32 Polyline segments on the quarter
  circle r(phi) = (100 sin phi, 100 - 100 cos phi, 0), phi in [0, pi/2] (radius 100, centre
  (0, 100, 0)), starting at the origin heading +x.

Run as ``python meshes/make_meshes.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt

__all__ = ["helix_nodes", "main", "quarter_circle_nodes", "write_msh", "write_xdmf"]

HERE = Path(__file__).resolve().parent


def helix_nodes(
    radius: float = 1.0, pitch: float = 0.5, turns: float = 2.0, segments: int = 96
) -> npt.NDArray[np.float64]:
    """Nodes on a helix about z, r(theta) = (R cos theta, R sin theta, p theta / (2 pi)).

    Returns:
        Shape (segments + 1, 3), equally spaced in theta in [0, 2 pi turns].
    """
    theta = np.linspace(0.0, 2.0 * np.pi * turns, segments + 1)
    return np.column_stack(
        [radius * np.cos(theta), radius * np.sin(theta), pitch * theta / (2.0 * np.pi)]
    )


def quarter_circle_nodes(radius: float = 100.0, segments: int = 32) -> npt.NDArray[np.float64]:
    """Nodes on r(phi) = (R sin phi, R - R cos phi, 0), phi in [0, pi/2].

    Returns:
        Shape (segments + 1, 3), equally spaced in phi.
    """
    phi = np.linspace(0.0, 0.5 * np.pi, segments + 1)
    return np.column_stack([radius * np.sin(phi), radius * (1.0 - np.cos(phi)), np.zeros_like(phi)])


def write_msh(path: Path, nodes: npt.NDArray[np.float64]) -> None:
    """Write a polyline as gmsh MSH 4.1 ASCII with 2-node line elements (type 1).

    The end nodes belong to point entities 1 and 2, the others to curve entity 1, as gmsh
    writes them.

    Args:
        path: output file.
        nodes: ordered nodes, shape (n, 3).
    """
    n = nodes.shape[0]
    lo, hi = nodes.min(axis=0), nodes.max(axis=0)

    def xyz(p: npt.NDArray[np.float64]) -> str:
        return " ".join(repr(float(v)) for v in p)

    out = ["$MeshFormat", "4.1 0 8", "$EndMeshFormat"]
    out += [
        "$Entities",
        "2 1 0 0",
        f"1 {xyz(nodes[0])} 0",
        f"2 {xyz(nodes[-1])} 0",
        f"1 {xyz(lo)} {xyz(hi)} 0 2 1 -2",
        "$EndEntities",
    ]
    out += ["$Nodes", f"3 {n} 1 {n}"]
    out += ["0 1 0 1", "1", xyz(nodes[0])]
    out += ["0 2 0 1", f"{n}", xyz(nodes[-1])]
    out += [f"1 1 0 {n - 2}"]
    out += [str(k) for k in range(2, n)]
    out += [xyz(nodes[k - 1]) for k in range(2, n)]
    out += ["$EndNodes"]
    out += ["$Elements", f"1 {n - 1} 1 {n - 1}", f"1 1 1 {n - 1}"]
    out += [f"{k} {k} {k + 1}" for k in range(1, n)]
    out += ["$EndElements"]
    path.write_text("\n".join(out) + "\n", encoding="utf-8")


def write_xdmf(path: Path, nodes: npt.NDArray[np.float64]) -> None:
    """Write a polyline as XDMF 3 with inline XML data (Polyline, 2 nodes per element).

    Args:
        path: output file.
        nodes: ordered nodes, shape (n, 3).
    """
    n = nodes.shape[0]
    conn = "\n".join(f"          {k} {k + 1}" for k in range(n - 1))
    geom = "\n".join("          " + " ".join(repr(float(v)) for v in p) for p in nodes)
    text = f"""<?xml version="1.0"?>
<Xdmf Version="3.0">
  <Domain>
    <Grid Name="centreline" GridType="Uniform">
      <Topology TopologyType="Polyline" NumberOfElements="{n - 1}" NodesPerElement="2">
        <DataItem Dimensions="{n - 1} 2" NumberType="Int" Format="XML">
{conn}
        </DataItem>
      </Topology>
      <Geometry GeometryType="XYZ">
        <DataItem Dimensions="{n} 3" NumberType="Float" Precision="8" Format="XML">
{geom}
        </DataItem>
      </Geometry>
    </Grid>
  </Domain>
</Xdmf>
"""
    path.write_text(text, encoding="utf-8")


def main() -> None:
    """Write ``helix.msh`` and ``quarter_circle.xdmf`` beside this script."""
    write_msh(HERE / "helix.msh", helix_nodes())
    write_xdmf(HERE / "quarter_circle.xdmf", quarter_circle_nodes())


if __name__ == "__main__":
    main()
