"""The block-spring solid (MODEL.md section 6, SolidProblem and SolidSolver) against hand
solutions.

Rows and columns of the square lattice decouple (central springs along the axes only), so a
loaded row is a 1-D chain of Hertz springs whose equilibrium can be solved by hand or with
scipy, independently of the package.
"""

import math
import re
import sys
import types

import numpy as np
import petsc4py
import pytest
from helpers import floating_row_force, solid
from scipy.optimize import brentq, fsolve

petsc4py.init(sys.argv[:1])  # harmless if already initialised
from petsc4py import PETSc  # noqa: E402

from pnm_petsc.model.errors import ConvergenceError, PhysicsError  # noqa: E402
from pnm_petsc.solver.lattice import Lattice, grid_view  # noqa: E402

A = 1e-3  # particle radius (m)
D = 2e-3  # cell depth (m)
H0 = 1e-4  # initial contraction a/10 (m)
E_STAR = 500e3  # effective modulus (Pa)
C_HERTZ = 4.0 / 3.0 * E_STAR * math.sqrt(A / 2.0)  # F = C h^1.5
K0 = 2.0 * E_STAR * math.sqrt(A * H0 / 2.0)  # stiffness at h0: 223.6 N/m
F0 = C_HERTZ * H0**1.5  # force at h0: 0.0149 N



def hertz(h):
    """Hand Hertz force (independent of pnm_petsc.model.physics)."""
    return C_HERTZ * max(h, 0.0) ** 1.5


def h_of_force(f):
    """Contraction of a spring carrying compressive force f > 0."""
    return (f / C_HERTZ) ** (2.0 / 3.0)


def make_cfg():
    return types.SimpleNamespace(a=A, D=D, h0=H0, E_star=E_STAR, k_stab=1e-6 * K0)


@pytest.fixture
def problem():
    """Factory of (lattice, mechanics) pairs, destroyed after the test."""
    made = []

    def make(Nx, Ny):
        lat = Lattice(Nx, Ny, PETSc.COMM_WORLD)
        mech = solid(lat, make_cfg())
        made.append((lat, mech))
        return lat, mech

    yield make
    for lat, mech in made:
        mech.destroy()
        lat.destroy()


def displacements(lat, mech):
    return grid_view(mech.u.getArray(readonly=True), 2, lat.nnx, lat.nny).copy()


def residual_norm(mech):
    f = mech.u.duplicate()
    mech.snes.computeFunction(mech.u, f)
    n = f.norm()
    f.destroy()
    return n


# ---------------------------------------------------------------------- 1. single node


@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("load", [0.3, 5.0])  # in units of F(h0): both closed / back open
def test_single_node_matches_hertz(problem, axis, load):
    lat, mech = problem(2, 2)
    assert (lat.nnx, lat.nny) == (3, 3)
    f = load * F0
    mech.force[axis, 1, 1] = f
    mech.solve()

    # F(h0 + u) - F(h0 - u) = f; the back spring opens once u > h0.
    u_exact = brentq(lambda u: hertz(H0 + u) - hertz(H0 - u) - f, 0.0, 1e-3,
                     xtol=1e-20, rtol=1e-15, maxiter=500)
    U = displacements(lat, mech)
    assert U[axis, 1, 1] == pytest.approx(u_exact, rel=1e-9)
    assert abs(U[1 - axis, 1, 1]) <= 1e-12 * u_exact
    # fixed outer nodes stay at exactly zero
    fixed = np.ones((3, 3), dtype=bool)
    fixed[1, 1] = False
    assert np.all(U[:, fixed] == 0.0)

    h = mech.springs()[axis]
    front = h[1, 1]  # spring from the node toward +axis
    back = h[0, 1] if axis == 0 else h[1, 0]  # spring behind it
    assert front == pytest.approx(H0 + u_exact, rel=1e-9)
    assert back == pytest.approx(H0 - u_exact, rel=1e-8, abs=1e-9 * H0)
    if load < 1.0:
        assert back > 0.0
        assert u_exact < H0
    else:
        # open contact: F(h0 + u) = f alone, i.e. h = h0 * load^(2/3)
        assert back <= 0.0
        assert front == pytest.approx(H0 * load ** (2.0 / 3.0), rel=1e-9)
    # the spring on the other axis is untouched
    other = mech.springs()[1 - axis]
    assert other[1, 1] == pytest.approx(H0, rel=1e-12)


# ---------------------------------------------------------------------- 2. symmetry


def chain_solution(forces):
    """Displacements of the free nodes of a 1-D Hertz chain with both ends fixed."""
    forces = np.asarray(forces, dtype=float)

    def res(u):
        full = np.concatenate([[0.0], u, [0.0]])
        h = H0 - np.diff(full)
        F = np.array([hertz(x) for x in h])
        return (F[1:] - F[:-1] - forces) / F0

    u = fsolve(res, np.zeros_like(forces), xtol=1e-12)
    assert np.max(np.abs(res(u))) < 1e-11
    return u


def test_symmetric_load_gives_symmetric_displacements(problem):
    lat, mech = problem(8, 8)
    p_pore = 2e3
    p = np.zeros((lat.nx, lat.ny))
    p[3:5, 3:5] = p_pore
    mech.problem.set_pressure(lat.pore_values_ghosts(p, box=True))
    mech.solve()
    ux, uy = displacements(lat, mech)
    umax = np.max(np.hypot(ux, uy))
    assert umax > 0.0
    tol = 1e-12 * umax
    idx = np.arange(9)
    np.testing.assert_allclose(ux, -ux[::-1, :], rtol=0, atol=tol)
    np.testing.assert_allclose(uy, -uy[:, ::-1], rtol=0, atol=tol)
    np.testing.assert_allclose(ux, uy.T, rtol=0, atol=tol)

    # away from the centre node (4, 4): u . (x - xc) >= 0, strictly in the loaded rows
    I, J = np.meshgrid(idx, idx, indexing="ij")
    outward = ux * (I - 4) + uy * (J - 4)
    assert np.all(outward >= -tol)
    for j in (3, 4, 5):
        for i in (1, 2, 3, 5, 6, 7):
            assert ux[i, j] * (i - 4) > 0.0
            assert uy[j, i] * (i - 4) > 0.0
    # no shear in a lattice of axial springs: unloaded rows do not move along x
    for j in (0, 1, 2, 6, 7, 8):
        assert np.all(np.abs(ux[:, j]) <= tol)

    # independent 1-D chain solutions of the loaded rows: node force a D p per loaded pore
    aDp = A * D * p_pore
    for j, n_pores in ((3, 1), (4, 2), (5, 1)):
        fx = np.zeros(7)  # free nodes i = 1..7
        fx[3 - 1] = -n_pores * aDp  # node (3, j): loaded pores to its east
        fx[5 - 1] = +n_pores * aDp  # node (5, j): loaded pores to its west
        np.testing.assert_allclose(ux[1:8, j], chain_solution(fx), rtol=0, atol=1e-9 * umax)


# ---------------------------------------------------------------------- 3. Jacobian


PETSC_RATIO = re.compile(r"\|\|J - Jfd\|\|_F/\|\|J\|\|_F = ([0-9.eE+-]+)")


def test_petsc_snes_test_jacobian(problem, capfd):
    opts = PETSc.Options()
    opts.setValue("mech_snes_test_jacobian", "")
    # PETSc's default differencing step is sqrt(eps) ~ 1.5e-8 in the units of u (metres),
    # 1.5e-4 of h0: its forward-difference truncation alone gives ratios ~ 2e-5 for a correct
    # Jacobian. A step of 1e-10 m (1e-6 h0) fits this problem's length scale.
    opts.setValue("mech_snes_test_err", "1e-10")
    try:
        lat, mech = problem(6, 6)
        p = np.zeros((lat.nx, lat.ny))
        p[2:4, 2:4] = 1e3
        p[1, 4] = 500.0
        mech.problem.set_pressure(lat.pore_values_ghosts(p, box=True))
        its = mech.solve()
    finally:
        opts.delValue("mech_snes_test_jacobian")
        opts.delValue("mech_snes_test_err")
    out = capfd.readouterr().out
    ratios = [float(x) for x in PETSC_RATIO.findall(out)]
    assert len(ratios) >= max(its, 1), out
    assert max(ratios) < 1e-5, out
    # small load: no contact opened
    h = mech.springs()
    assert np.nanmin(h) > 0.0


def test_jacobian_matches_finite_differences(problem):
    lat, mech = problem(4, 4)
    n = 2 * 5 * 5
    rng = np.random.default_rng(1)
    x = mech.u.duplicate()
    # every entry (fixed nodes too) within 0.2 h0: all contractions in [0.6, 1.4] h0
    x0 = rng.uniform(-0.2 * H0, 0.2 * H0, size=n)
    x.setArray(x0)
    mech.force[:, 1:4, 1:4] = rng.uniform(-0.1 * F0, 0.1 * F0, size=(2, 3, 3))

    mech.snes.computeJacobian(x, mech.problem.J)
    Jd = mech.problem.J.convert("dense").getDenseArray().copy()
    assert Jd.shape == (n, n)

    fp, fm = x.duplicate(), x.duplicate()
    dx = 1e-6 * H0
    Jfd = np.zeros((n, n))
    for c in range(n):
        xp = x0.copy()
        xp[c] += dx
        x.setArray(xp)
        mech.snes.computeFunction(x, fp)
        xp[c] -= 2 * dx
        x.setArray(xp)
        mech.snes.computeFunction(x, fm)
        Jfd[:, c] = (fp.getArray() - fm.getArray()) / (2 * dx)
    for v in (x, fp, fm):
        v.destroy()

    err = np.linalg.norm(Jd - Jfd) / np.linalg.norm(Jd)
    assert err < 1e-6
    # the only intended difference is k_stab on the diagonal of the free-node rows
    fixed = np.zeros((2, 5, 5), dtype=bool)
    fixed[:, [0, 4], :] = True
    fixed[:, :, [0, 4]] = True
    free = ~fixed.ravel(order="F")  # PETSc order: d fastest, then i, then j
    Jd_no_stab = Jd - np.diag(np.where(free, 1e-6 * K0, 0.0))
    assert np.linalg.norm(Jd_no_stab - Jfd) / np.linalg.norm(Jd) < 1e-8
    np.testing.assert_allclose(Jd, Jd.T, rtol=0, atol=1e-12 * np.abs(Jd).max())
    # stiffness on the diagonal of a free node is the sum of its two springs' K (> 0)
    assert np.all(np.diag(Jd)[free] > K0)


# ---------------------------------------------------------------------- 4. carried to contact


def load_open_row(mech, pull, push):
    """Row j = 2 of a 4x4 lattice: nodes 1 and 3 pulled apart, node 2 pushed toward 3."""
    mech.force[:] = 0.0
    mech.force[0, 1, 2] = -pull
    mech.force[0, 3, 2] = +pull
    mech.force[0, 2, 2] = +push


def test_node_with_open_contacts_is_carried_to_next_contact(problem):
    lat, mech = problem(4, 4)
    pull, push = 20.0 * F0, 2.0 * F0
    load_open_row(mech, pull, push)
    mech.solve()
    ux, uy = displacements(lat, mech)
    hx = mech.springs()[0]

    # hand solution: spring 0-1 carries pull, 1-2 open, 2-3 carries push, 3-4 pull + push
    h01, h23, h34 = h_of_force(pull), h_of_force(push), h_of_force(pull + push)
    u1 = H0 - h01
    u3 = h34 - H0
    u2 = u3 + h23 - H0
    assert ux[1, 2] == pytest.approx(u1, rel=1e-9)
    assert ux[2, 2] == pytest.approx(u2, rel=1e-9)
    assert ux[3, 2] == pytest.approx(u3, rel=1e-9)
    assert hx[2, 2] > 0.0  # node (2, 2) touches node (3, 2)
    assert hx[1, 2] < 0.0  # and has left node (1, 2)
    assert hx[1, 2] == pytest.approx(H0 - (u2 - u1), rel=1e-9)
    assert np.all(np.abs(uy) <= 1e-12 * abs(u2))

    # force balance at node (2, 2) from the package's contractions, by hand
    east, west = hertz(hx[2, 2]), hertz(hx[1, 2])
    assert west == 0.0
    assert abs(east - west - push) <= 1e-9 * push
    # and at its neighbours
    assert abs(hertz(hx[1, 2]) - hertz(hx[0, 2]) + pull) <= 1e-9 * pull
    assert abs(hertz(hx[3, 2]) - hertz(hx[2, 2]) - pull) <= 1e-9 * pull
    assert residual_norm(mech) <= 1e-9 * F0


# ---------------------------------------------------------------------- 5. contacts close again


def test_opened_contacts_close_when_load_removed(problem):
    lat, mech = problem(4, 4)
    load_open_row(mech, 20.0 * F0, 2.0 * F0)
    mech.force[1, 2, 1] = -10.0 * F0  # open a y-contact too
    mech.force[1, 2, 3] = +10.0 * F0
    mech.solve()
    h = mech.springs()
    assert np.nanmin(h) < 0.0  # something opened
    assert np.sum(h < 0.0) >= 2

    mech.force[:] = 0.0
    mech.solve()
    h = mech.springs()
    valid = ~np.isnan(h)
    assert valid.sum() == 2 * 4 * 5
    np.testing.assert_allclose(h[valid], H0, rtol=1e-10)
    assert np.all(h[valid] > 0.0)
    assert np.max(np.abs(displacements(lat, mech))) <= 1e-10 * H0


def test_energy_gradient_is_the_residual(problem):
    # The line-search objective must be the potential of the residual, open contacts too.
    lat, mech = problem(6, 5)
    rng = np.random.default_rng(4)
    x = mech.u.duplicate()
    U = grid_view(x.getArray(), 2, lat.nnx, lat.nny)
    U[...] = rng.uniform(-1.5 * H0, 1.5 * H0, U.shape)  # opens some contacts, squeezes others
    h = mech.problem.springs(x)
    assert np.nanmin(h) < 0.0 < np.nanmax(h)
    mech.force[...] = np.where(mech.problem.fixed, 0.0, rng.uniform(-F0, F0, mech.force.shape))
    g = x.duplicate()
    mech.snes.computeFunction(x, g)
    grad = g.getArray().copy()
    x0 = x.getArray().copy()
    fd = np.zeros_like(x0)
    dx = 1e-7 * H0
    for c in range(x0.size):
        for sign in (1.0, -1.0):
            xp = x0.copy()
            xp[c] += sign * dx
            x.setArray(xp)
            fd[c] += sign * mech.problem.energy(x) / (2 * dx)
    x.destroy()
    g.destroy()
    assert np.max(np.abs(fd - grad)) <= 1e-6 * F0


def test_energy_line_search_solves_where_backtracking_on_the_force_stalls(problem):
    lat, mech = problem(8, 4)
    plain = solid(lat, make_cfg())
    plain.energy_atol = np.inf  # no energy retry: backtracking on |F|, then cp
    try:
        plain.force[...] = floating_row_force(lat, F0, 23)
        if lat.mpi.size == 1:  # the stall is a serial run's path
            with pytest.raises(ConvergenceError, match="reason -6"):
                plain.solve()
    finally:
        plain.destroy()
    mech.force[...] = floating_row_force(lat, F0, 23)
    mech.solve()
    assert mech.energy_retries == 1
    assert residual_norm(mech) <= 1e-9 * F0
    hx = mech.springs()[0]
    ux = displacements(lat, mech)[0]
    assert np.sum(hx[:, 2] < 0.0) >= 1  # the pull opened the row
    # force balance of every free node of the row, from the package's contractions by hand
    if lat.I.size and lat.mpi.size == 1:
        for i in range(1, 8):
            east, west = hertz(hx[i, 2]), hertz(hx[i - 1, 2])
            assert abs(east - west - mech.force[0, i, 2]) <= 1e-8 * F0
        assert ux[0, 2] == 0.0 and ux[8, 2] == 0.0


# ---------------------------------------------------------------------- 6. radii


def radius_hand(r0, h):
    """r = r0 + a [sqrt(1 + (1 - h/2a)^2) - sqrt(1 + (1 - h0/2a)^2)], written out."""
    return r0 + A * (math.sqrt(1.0 + (1.0 - h / (2 * A)) ** 2)
                     - math.sqrt(1.0 + (1.0 - H0 / (2 * A)) ** 2))


def test_outward_push_opens_and_widens_throats_of_loaded_pore(problem):
    lat, mech = problem(4, 4)
    f = 3.0 * F0  # each corner node of the pore is pushed out by f along x and y
    p = np.zeros((lat.nx, lat.ny))
    p[1, 1] = f / (A * D)
    mech.problem.set_pressure(lat.pore_values_ghosts(p, box=True))
    np.testing.assert_allclose(mech.force[:, 1, 1], [-f, -f], rtol=1e-14)
    np.testing.assert_allclose(mech.force[:, 2, 2], [f, f], rtol=1e-14)
    mech.solve()

    r0 = np.full((2, lat.nnx, lat.nny), 0.5 * A)
    r, h = mech.radii(r0)

    # hand solution of rows/columns 1 and 2: the pore's spring opens, the others carry f
    hf = h_of_force(f)
    h_open = 4.0 * H0 - 3.0 * hf
    assert h_open < 0.0
    expected = np.full((2, 5, 5), H0)
    for k in (1, 2):
        expected[0, [0, 2, 3], k] = hf
        expected[0, 1, k] = h_open
        expected[1, k, [0, 2, 3]] = hf
        expected[1, k, 1] = h_open
    expected[0, 4, :] = np.nan
    expected[1, :, 4] = np.nan
    np.testing.assert_allclose(h, expected, rtol=1e-9, atol=1e-12 * H0)

    # the four throats of pore (1, 1): south x(1,1), north x(1,2), west y(1,1), east y(2,1)
    pore = [(0, 1, 1), (0, 1, 2), (1, 1, 1), (1, 2, 1)]
    for d, i, j in pore:
        assert h[d, i, j] < 0.0
        assert r[d, i, j] > r0[d, i, j]
        assert r[d, i, j] == pytest.approx(radius_hand(0.5 * A, h_open), rel=1e-9)
    # compressed springs narrow, untouched ones keep r0
    assert r[0, 0, 1] < 0.5 * A
    assert r[0, 0, 1] == pytest.approx(radius_hand(0.5 * A, hf), rel=1e-9)
    assert r[0, 1, 3] == pytest.approx(0.5 * A, rel=1e-12)
    # edges that do not exist: nan contraction, r0 radius
    assert np.all(np.isnan(h[0, 4, :])) and np.all(r[0, 4, :] == r0[0, 4, :])


def test_contraction_beyond_2a_raises_physics_error(problem):
    lat, mech = problem(2, 2)
    # F(2a) = F0 * 20^1.5 ~ 89 F0; 200 F0 drives the east spring of node (1, 1) to 3.4 a.
    mech.force[0, 1, 1] = 200.0 * F0
    r0 = np.full((2, lat.nnx, lat.nny), 0.5 * A)
    mech.solve()  # Newton reaches the (unphysical) equilibrium: no ConvergenceError
    # The west spring opens, so the east one carries the load alone: F(h) = 200 F0.
    h = mech.springs()[0]
    assert h[0, 1] < 0.0
    assert h[1, 1] == pytest.approx(h_of_force(200.0 * F0), rel=1e-9)
    assert h[1, 1] > 2.0 * A
    with pytest.raises(PhysicsError, match=r"beyond 2a .* 1 spring\(s\), first: x-spring \(1, 1\)"):
        mech.radii(r0)


def test_non_positive_radius_raises_physics_error(problem):
    lat, mech = problem(2, 2)
    # east spring of node (1, 1) at h = 1.5 a (< 2a): r = 0.2 a + a (sqrt(1.0625) - 1.3793) < 0
    mech.force[0, 1, 1] = hertz(1.5 * A)
    mech.solve()
    assert mech.springs()[0][1, 1] == pytest.approx(1.5 * A, rel=1e-9)
    r0 = np.full((2, lat.nnx, lat.nny), 0.5 * A)
    r, _ = mech.radii(r0)  # fine with r0 = a/2
    assert r[0, 1, 1] == pytest.approx(radius_hand(0.5 * A, 1.5 * A), rel=1e-9)
    r0[0, 1, 1] = 0.2 * A
    with pytest.raises(PhysicsError, match="non-positive throat radius"):
        mech.radii(r0)
