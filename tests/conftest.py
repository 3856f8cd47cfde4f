import gc

from mpi4py import MPI

import pytest

import fenicsbeam  # noqa: F401  (imports dolfinx_solver first on the wheel stack)


@pytest.fixture(autouse=True)
def _collective_teardown():
    yield
    gc.collect()
    MPI.COMM_WORLD.barrier()
