"""The invasion state (MODEL.md sections 4 and 8): the inlet, invasion, trapping, and its
part of a checkpoint."""

from types import SimpleNamespace

import numpy as np
import pytest
from petsc4py import PETSc

from pnm_petsc.model.config import Config
from pnm_petsc.solver.lattice import Lattice
from pnm_petsc.solver.state import (
    FREE,
    FREE_INVADED,
    HELD_INJ,
    HELD_ZERO,
    TRAPPED,
    InvasionState,
)

pytestmark = pytest.mark.unit


@pytest.fixture
def lattice():
    lat = Lattice(8, 6, PETSc.COMM_SELF)
    yield lat
    lat.destroy()


def test_the_four_centre_pores_are_the_inlet(lattice):
    st = InvasionState(lattice, Config(Nx=8, Ny=6))
    assert set(zip(*np.nonzero(st.inlet), strict=True)) == {(3, 2), (3, 3), (4, 2), (4, 3)}
    assert (st.kind[st.inlet] == HELD_INJ).all() and (st.s[st.inlet] == 1.0).all()
    assert np.isinf(st.t_invaded[~st.inlet]).all() and st.invaded.sum() == 4


def test_invaded_pores_are_free_or_held_by_the_invaders_viscosity(lattice):
    for mu_in, kind in ((28e-3, FREE_INVADED), (0.0, HELD_INJ)):
        st = InvasionState(lattice, Config(Nx=8, Ny=6, mu_in=mu_in))
        st.advance(st.s, 0.25, 0.0)
        full = np.zeros_like(st.inlet)
        full[0, 0] = full[3, 2] = True  # an inlet pore is invaded already
        new = st.invade(full)
        assert new.sum() == 1 and new[0, 0] and st.kind[0, 0] == kind
        assert st.t_invaded[0, 0] == 0.25 and st.t_invaded[3, 2] == 0.0


def test_an_enclosed_region_is_trapped_or_held_at_zero(lattice):
    # a ring of invaded pores around (1..2, 1..2) encloses four pores
    for trapping, kind in ((True, TRAPPED), (False, HELD_ZERO)):
        st = InvasionState(lattice, Config(Nx=8, Ny=6, trapping=trapping))
        ring = np.zeros_like(st.inlet)
        ring[0:4, 0:4] = True
        ring[1:3, 1:3] = False
        st.kind[ring] = FREE_INVADED
        st.p[...] = 7.0
        st.update_trapping()
        inside = np.zeros_like(ring)
        inside[1:3, 1:3] = True
        assert (st.kind[inside] == kind).all()
        assert (st.kind[~inside & ~ring & ~st.inlet] == FREE).all()
        assert (st.p_trapped[inside] == (7.0 if trapping else 0.0)).all()


def test_the_state_comes_back_from_its_checkpoint(lattice):
    st = InvasionState(lattice, Config(Nx=8, Ny=6))
    st.advance(st.s + 0.1, 2.0, 1e-9)
    st.step, st.P_inj, st.percolated = 5, 123.0, True
    st.invade(np.eye(8, 6, dtype=bool))
    scalars, fields = st.checkpoint()
    back = InvasionState(lattice, Config(Nx=8, Ny=6))
    back.restore(SimpleNamespace(scalars=scalars, field=lambda name, kind: fields[name][1]))
    for name in ("kind", "s", "p", "p_trapped", "t_invaded"):
        np.testing.assert_array_equal(getattr(back, name), getattr(st, name))
    assert (back.t, back.step, back.P_inj, back.V_out, back.percolated) == \
        (st.t, st.step, st.P_inj, st.V_out, st.percolated)
    assert back.pv == st.pv
