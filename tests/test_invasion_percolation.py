"""The vanishing-rate, inviscid limit is invasion percolation (MODEL.md section 5)."""

import numpy as np
import pytest
from helpers import invasion_percolation
from petsc4py import PETSc

from pnm_petsc.model.config import Config
from pnm_petsc.solver.simulation import Simulation


@pytest.mark.parametrize("trapping", [True, False])
def test_order_equals_classic_invasion_percolation(trapping):
    cfg = Config.from_dict(dict(Nx=16, Ny=16, lam=0.9, seed=11, mu_in=0.0, q=1e-15,
                                mechanics=False, trapping=trapping))
    sim = Simulation(cfg, PETSc.COMM_WORLD)
    sim.run()
    assert sim.percolated
    t = sim.state.t_invaded.copy()
    t[sim.state.inlet] = np.inf
    done = np.isfinite(t)
    idx = np.argsort(t[done], kind="stable")
    got = [tuple(int(v) for v in ij) for ij in np.argwhere(done)[idx]]
    ref = invasion_percolation(sim.radii.r, cfg.Nx, cfg.Ny, trapping=trapping)
    assert len(got) > 10
    assert got == ref
    # One pore per step: the invasion is a sequence of single Haines events.
    assert sim.step == len(ref)
