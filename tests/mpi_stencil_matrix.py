"""The in-place ``StencilMatrix`` of more than one rank against ``setValuesLocalRCV``.

``mpiexec -n N python tests/mpi_stencil_matrix.py``: fills the pressure stencil (pore DMDA)
with and without the bordered inlet's entries outside the stencil (``solver.inlet``), and
the Mindlin solid's (node DMDA, 2 dofs, 8 entries a row) with random values three times
both ways and prints the largest difference of their products with random vectors, and
whether the fast one shares its values (for ``test_parallel``).
"""

import sys

import numpy as np
import petsc4py

petsc4py.init(sys.argv[:1])
from helpers import solid  # noqa: E402
from petsc4py import PETSc  # noqa: E402

from pnm_petsc.model.config import Config  # noqa: E402
from pnm_petsc.solver.assembly import StencilMatrix  # noqa: E402
from pnm_petsc.solver.inlet import InletNode  # noqa: E402
from pnm_petsc.solver.lattice import Lattice  # noqa: E402

lat = Lattice(10, 8, PETSc.COMM_WORLD)
mech = solid(lat, Config.from_dict(dict(Nx=10, Ny=8, contact="mindlin")))
inlet = InletNode(lat, Config.from_dict(dict(Nx=10, Ny=8)))
cases = [(lat.local_rows[:, None], lat.local_cols, lat.pore_da.createMatrix, None),
         (lat.local_rows[:, None], lat.local_cols, lat.pore_da.createMatrix, inlet.extra),
         (*mech.problem.pattern, lat.node_da.createMatrix, None)]
rng = np.random.default_rng(1 + lat.mpi.rank)
worst, shared = 0.0, True
for rows, cols, make, extra in cases:
    fast = StencilMatrix(rows, cols, lat.comm, make, extra=extra)
    slow = StencilMatrix(rows, cols, lat.comm, make, in_place=False, extra=extra)
    n_extra = 0 if extra is None else extra[0].size
    shared &= fast.shares_values and not slow.shares_values
    for _ in range(3):  # rewritten values, not only the first ones, must reach PETSc
        vals = np.where(cols >= 0, rng.standard_normal(cols.shape), 0.0)
        extra_vals = rng.standard_normal(n_extra)
        fast.set_values(vals, extra_vals)
        slow.set_values(vals, extra_vals)
        x = fast.mat.createVecRight()
        x.setRandom()
        y1, y2 = fast.mat.createVecLeft(), slow.mat.createVecLeft()
        fast.mat.mult(x, y1)
        slow.mat.mult(x, y2)
        worst = max(worst, float(np.max(np.abs(y1.getArray() - y2.getArray()), initial=0.0)))
worst = lat.mpi.allreduce(worst, op=__import__("mpi4py").MPI.MAX)
shared = lat.mpi.allreduce(shared, op=__import__("mpi4py").MPI.LAND)
if lat.mpi.rank == 0:
    print(f"max difference {worst:.3e} shared {shared}")
