"""fenicsbeam: open chains of geometrically exact 3D beams and joints, on FEniCSx.

Import order matters on the PyPI wheel stack: ``dolfinx_solver`` (which loads ``mpi4py``
first) before ``dolfinx`` or ``petsc4py``. On Debian's stack it is absent and not needed.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util

if importlib.util.find_spec("dolfinx_solver") is not None:
    import dolfinx_solver  # noqa: F401  (orders mpi4py ahead of the compiled bindings)

from fenicsbeam.scene import Scene, SceneError, load_scene, parse_scene

try:
    __version__ = importlib.metadata.version("fenicsbeam")
except importlib.metadata.PackageNotFoundError:  # a source tree that is not installed
    __version__ = "0.0.0"

__all__ = ["Scene", "SceneError", "__version__", "load_scene", "parse_scene"]
