import gc

import fenicsbeam  # noqa: F401  (imports dolfinx_solver first on the wheel stack)

import pytest
from mpi4py import MPI


@pytest.fixture(autouse=True)
def _collective_teardown():
    yield
    gc.collect()
    MPI.COMM_WORLD.barrier()
