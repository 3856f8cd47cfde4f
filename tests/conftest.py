import gc
import os

from mpi4py import MPI

import pytest

import fenicsbeam  # noqa: F401  (imports dolfinx_solver first on the wheel stack)

# Every set-up that finds a recipe makes its UFL forms too and checks that they are the
# recipe's (fenicsbeam.recipe), here and in the demos' and CLI's subprocesses: each test's
# second set-up of a structure tests the recipes' key.
os.environ.setdefault("FENICSBEAM_RECIPES", "check")


@pytest.fixture(autouse=True)
def _collective_teardown():
    yield
    gc.collect()
    MPI.COMM_WORLD.barrier()
