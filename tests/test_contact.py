"""Tangential (Mindlin) contacts of the block-spring solid (MODEL.md section 6, issue #16).

References independent of the package: the shear modulus a lattice of tangential springs
implies, a hand-solved single node, and a direct sparse solve (scipy) of the linearised
lattice; the axial model (``contact = "normal"``) is run on the same loads for contrast.
"""

import math
import re
import sys
import types

import numpy as np
import petsc4py
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl
from helpers import solid
from scipy.optimize import fsolve

petsc4py.init(sys.argv[:1])
from petsc4py import PETSc  # noqa: E402

from pnm_petsc.post.anisotropy import axis_diagonal_ratio  # noqa: E402
from pnm_petsc.solver.lattice import Lattice, grid_view  # noqa: E402

A, D, H0, E_STAR, NU, MU_F = 1e-3, 2e-3, 1e-4, 500e3, 0.25, 0.5
K0 = 2.0 * E_STAR * math.sqrt(A * H0 / 2.0)  # normal stiffness at h0 (223.6 N/m)
F0 = 4.0 / 3.0 * E_STAR * math.sqrt(A / 2.0) * H0**1.5  # force at h0 (0.0149 N)



def g_star(nu):
    """G* of identical grains, written out: G / (2 (2 - nu)), G = E / (2 (1 + nu))."""
    E = 2.0 * (1.0 - nu * nu) * E_STAR
    return E / (2.0 * (1.0 + nu)) / (2.0 * (2.0 - nu))


def kt_hand(h, nu=NU):
    """Mindlin no-slip stiffness 8 G* sqrt(a h / 2) (0 when open)."""
    return 8.0 * g_star(nu) * math.sqrt(A * max(h, 0.0) / 2.0)


def hertz(h):
    return 4.0 / 3.0 * E_STAR * math.sqrt(A / 2.0) * max(h, 0.0) ** 1.5


def mindlin_hand(h, delta):
    """Mindlin-Cattaneo at constant normal force, written out: T = mu F (1 - (1 - x)^1.5),
    x = delta / delta_s, delta_s = 3 mu F / (2 K_t0); full slip mu F beyond."""
    if h <= 0.0:
        return 0.0
    limit = MU_F * hertz(h)
    x = abs(delta) / (3.0 * limit / (2.0 * kt_hand(h)))
    return math.copysign(limit * (1.0 - (1.0 - min(x, 1.0)) ** 1.5), delta)


def make_cfg(contact, nu=NU, mu_f=MU_F):
    return types.SimpleNamespace(a=A, D=D, h0=H0, E_star=E_STAR, k_stab=1e-6 * K0,
                                 contact=contact, nu=nu, mu_f=mu_f)


@pytest.fixture
def problem():
    """Factory of (lattice, mechanics) pairs, destroyed after the test."""
    made = []

    def make(Nx, Ny, contact="mindlin", nu=NU):
        lat = Lattice(Nx, Ny, PETSc.COMM_WORLD)
        mech = solid(lat, make_cfg(contact, nu))
        made.append((lat, mech))
        return lat, mech

    yield make
    for lat, mech in made:
        mech.destroy()
        lat.destroy()


def displacements(lat, mech):
    return grid_view(mech.u.getArray(readonly=True), 2, lat.nnx, lat.nny).copy()


def load_pressure(lat, mech, p):
    mech.problem.set_pressure(lat.pore_values_ghosts(np.asarray(p, dtype=float), box=True))


def linear_lattice(N, p, kn, kt):
    """Direct sparse solve of the linearised lattice under pore pressures ``p``.

    Every contact is a linear normal spring ``kn`` on the displacement along its axis and a
    tangential spring ``kt`` on the one across it; outer nodes fixed; node forces from the
    four pores around each node, ``a D p`` along each axis (MODEL.md section 6).
    """
    n = N + 1
    I, J = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    fixed = (I == 0) | (I == N) | (J == 0) | (J == N)
    dof = 2 * (I + n * J)  # + 0 for ux, + 1 for uy
    rows, cols, vals = [], [], []
    for axis in (0, 1):
        a_, b_ = (np.s_[:-1, :], np.s_[1:, :]) if axis == 0 else (np.s_[:, :-1], np.s_[:, 1:])
        for comp, k in ((axis, kn), (1 - axis, kt)):
            ia, ib = dof[a_] + comp, dof[b_] + comp
            fa, fb = ~fixed[a_], ~fixed[b_]
            for r, c, v, m in ((ia, ia, k, fa), (ib, ib, k, fb), (ia, ib, -k, fa & fb),
                               (ib, ia, -k, fa & fb)):
                rows.append(r[m])
                cols.append(c[m])
                vals.append(np.full(m.sum(), v))
    K = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(2 * n * n, 2 * n * n))
    P = np.zeros((N + 2, N + 2))
    P[1:-1, 1:-1] = p
    sw, se, nw, ne = P[:-1, :-1], P[1:, :-1], P[:-1, 1:], P[1:, 1:]
    f = np.zeros(2 * n * n)
    f[dof.ravel()] = (A * D * ((sw + nw) - (se + ne))).ravel()
    f[dof.ravel() + 1] = (A * D * ((sw + se) - (nw + ne))).ravel()
    free = np.flatnonzero(~np.repeat(fixed.ravel(), 2))
    u = np.zeros(2 * n * n)
    u[free] = spl.spsolve(K[free][:, free].tocsc(), f[free])
    return np.stack([u[dof], u[dof + 1]])


def disk(N, radius, value):
    """Uniform pressure on the pores whose centres are within ``radius`` of the centre."""
    c = np.arange(N) + 0.5
    X, Y = np.meshgrid(c, c, indexing="ij")
    return np.where(np.hypot(X - N / 2, Y - N / 2) <= radius, value, 0.0)


# ---------------------------------------------------------------------- 1. shear modulus


@pytest.mark.parametrize("nu", [0.0, 0.25, 0.4])
def test_uniform_shear_gives_the_shear_modulus_of_the_springs(problem, nu):
    # A long strip (64 x 4) with row j = 2 pushed along x: away from the ends every column
    # is a chain of tangential springs, fixed at j = 0 and j = 4, in uniform shear
    # gamma = du_x/dy on each side. At small strain the springs imply G = tau / gamma =
    # K_t / D (each contact carries the shear of a 2a x D face over a height 2a).
    lat, mech = problem(64, 4, nu=nu)
    f = 1e-5 * F0
    mech.force[0, 1:64, 2] = f
    mech.solve()
    ux, uy = displacements(lat, mech)
    mid = 32
    tau = (f / 2.0) / (2.0 * A * D)  # half the load goes up, half down
    gamma = ux[mid, 2] / (2.0 * 2.0 * A)  # over two spacings
    # partial slip softens the springs by a relative x / 4, x = delta / delta_s ~ 1e-5 here
    assert tau / gamma == pytest.approx(kt_hand(H0, nu) / D, rel=1e-5)
    if nu == 0.0:  # K_t = K_n: the isotropic lattice
        assert tau / gamma == pytest.approx(K0 / D, rel=1e-5)
    # uniform: linear between the fixed rows, no y motion, and contractions stay h0 (the
    # shear does not load the normal springs)
    assert ux[mid, 1] == pytest.approx(ux[mid, 2] / 2.0, rel=1e-7)
    assert np.all(uy == 0.0)
    np.testing.assert_allclose(mech.springs()[1][mid, :4], H0, rtol=1e-12)


@pytest.mark.parametrize("load", [0.2, 0.5, 0.9])  # of the sliding limit mu_f F_n
def test_finite_shear_follows_the_mindlin_partial_slip_curve(problem, load):
    # Same strip: each column side carries T = f / 2 = load mu_f F(h0). Mindlin-Cattaneo
    # at constant normal force: T = mu_f F_n (1 - (1 - x)^(3/2)), x = delta / delta_s,
    # delta_s = 3 mu_f F_n / (2 K_t0) (= mu_f h0 / (K_t0 / K_n) for Hertz).
    lat, mech = problem(64, 4)
    f = 2.0 * load * MU_F * F0
    mech.force[0, 1:64, 2] = f
    mech.solve()
    ux = displacements(lat, mech)[0]
    delta_s = 3.0 * MU_F * F0 / (2.0 * kt_hand(H0))
    x = 1.0 - (1.0 - load) ** (2.0 / 3.0)
    # (the ends' boundary layer decays more slowly as the springs soften: 3e-7 at 0.9)
    assert ux[32, 2] / 2.0 == pytest.approx(x * delta_s, rel=2e-6)
    # secant modulus below the small-strain one, more so near sliding
    assert (f / 2.0) / (ux[32, 2] / 2.0) < kt_hand(H0)


def test_axial_lattice_has_no_shear_stiffness(problem):
    # The same strip with axial springs only: rows slide freely over each other, so the
    # load is carried by the row's own chain to its fixed ends (k_stab only across rows).
    lat, mech = problem(64, 4, contact="normal")
    f = 1e-3 * F0
    mech.force[0, 1:64, 2] = f
    mech.solve()
    ux = displacements(lat, mech)[0]
    assert np.all(ux[:, 1] == 0.0) and np.all(ux[:, 3] == 0.0)
    # a chain of 64 springs under a uniform load: f 64^2 / (8 K0) in the middle, 400 times
    # what the tangential springs allow (f / K_t)
    assert ux[32, 2] == pytest.approx(f * 64**2 / (8.0 * K0), rel=1e-3)
    assert ux[32, 2] > 100.0 * f / kt_hand(H0)


# ---------------------------------------------------------------------- 2. isotropy


@pytest.fixture(scope="module")
def patch_ratios():
    """Axis/diagonal ratio of mean |u| in a ring 3-15 pores outside a pressure disk."""
    out = {}
    for contact in ("normal", "mindlin"):
        lat = Lattice(80, 80, PETSc.COMM_WORLD)
        mech = solid(lat, make_cfg(contact))
        for radius in (5, 10):
            mech.u.set(0.0)
            load_pressure(lat, mech, disk(80, radius, 1e3)[lat.I, lat.J])
            mech.solve()
            u = lat.gather_nodes(displacements(lat, mech))
            out[contact, radius] = axis_diagonal_ratio(u, (40, 40), radius + 3, radius + 15)
        mech.destroy()
        lat.destroy()
    return out


@pytest.mark.parametrize("radius", [5, 10])
def test_pressure_patch_is_nearly_isotropic_with_mindlin(patch_ratios, radius):
    # Linearised lattice, nu = 0.25: 1.11 at radius 5 and 1.08 at radius 10 (a square
    # lattice with K_t < K_n is mildly anisotropic; exactly isotropic at K_t = K_n)
    assert abs(patch_ratios["mindlin", radius] - 1.0) < 0.15


@pytest.mark.parametrize("radius", [5, 10])
def test_pressure_patch_makes_a_cross_with_axial_springs(patch_ratios, radius):
    # Only the rows and columns through the disk move: 119 at radius 5, 11 at radius 10
    assert patch_ratios["normal", radius] > 1.3


def test_linearised_lattice_gives_the_same_ratios():
    # The scipy reference alone: the isotropic limit K_t = K_n, and the measure itself
    p = disk(80, 10, 1.0)
    ratio = {kt: axis_diagonal_ratio(linear_lattice(80, p, 1.0, kt), (40, 40), 13, 25)
             for kt in (0.0, 6.0 / 7.0, 1.0)}
    assert ratio[0.0] > 5.0
    assert 1.0 < ratio[6.0 / 7.0] < 1.15
    assert abs(ratio[1.0] - 1.0) < 0.05


# ---------------------------------------------------------------------- 3. linear limit


@pytest.mark.parametrize("contact", ["normal", "mindlin"])
def test_small_loads_agree_with_a_direct_solve_of_the_linearised_lattice(problem, contact):
    N = 16
    lat, mech = problem(N, N, contact=contact)
    p0 = np.random.default_rng(3).uniform(0.0, 1.0, (N, N))
    kt = 6.0 / 7.0 * K0 if contact == "mindlin" else 0.0
    diff = {}
    for scale in (0.1, 10.0):  # Pa: u_max / h0 about 1e-5 and 1e-3
        mech.u.set(0.0)
        load_pressure(lat, mech, scale * p0[lat.I, lat.J])
        mech.solve()
        u = lat.gather_nodes(displacements(lat, mech))
        ref = linear_lattice(N, scale * p0, K0, kt)
        diff[scale] = np.max(np.abs(np.moveaxis(u, -1, 0) - ref)) / np.max(np.abs(ref))
    # At u/h0 ~ 1e-5 within 2e-6 (the SNES stops at |F| <= 1e-10 |F_0|); what remains is
    # the springs' nonlinearity, which grows with the load (100 x here)
    assert diff[0.1] < 2e-6
    assert 50.0 < diff[10.0] / diff[0.1] < 200.0


# ---------------------------------------------------------------------- 4. one node by hand


def test_single_node_with_an_open_contact_by_hand(problem):
    # Node (1, 1) of a 2 x 2 lattice pulled hard along +x (its west contact opens) and
    # pushed along +y. By hand: x balance F(h0 + ux) - F(h0 - ux) + T(h0 + uy, ux) +
    # T(h0 - uy, ux) = fx, y balance F(h0 + uy) - F(h0 - uy) + T(h0 + ux, uy) + T(h0 - ux,
    # uy) = fy, with the open contact (h0 - ux < 0) carrying neither force.
    lat, mech = problem(2, 2)
    fx, fy = 20.0 * F0, 0.3 * F0
    mech.force[:, 1, 1] = fx, fy
    mech.solve()

    def res(v):
        ux, uy = v * H0
        return np.array([
            hertz(H0 + ux) - hertz(H0 - ux) + mindlin_hand(H0 + uy, ux)
            + mindlin_hand(H0 - uy, ux) - fx,
            hertz(H0 + uy) - hertz(H0 - uy) + mindlin_hand(H0 + ux, uy)
            + mindlin_hand(H0 - ux, uy) - fy,
        ]) / F0

    ref = fsolve(res, [3.0, 0.1], xtol=1e-13) * H0
    assert np.max(np.abs(res(ref / H0))) < 1e-12
    U = displacements(lat, mech)
    assert ref[0] > H0  # the west contact is open
    np.testing.assert_allclose(U[:, 1, 1], ref, rtol=1e-9)
    h = mech.springs()
    assert h[0][0, 1] < 0.0 < h[0][1, 1]


# ---------------------------------------------------------------------- 5. Jacobian


PETSC_RATIO = re.compile(r"\|\|J - Jfd\|\|_F/\|\|J\|\|_F = ([0-9.eE+-]+)")


def test_petsc_snes_test_jacobian_with_mindlin(problem, capfd):
    opts = PETSc.Options()
    opts.setValue("mech_snes_test_jacobian", "")
    opts.setValue("mech_snes_test_err", "1e-10")  # see test_mechanics.py
    try:
        lat, mech = problem(6, 6)
        p = np.zeros((lat.nx, lat.ny))
        p[2:4, 2:4] = 1e3
        p[1, 4] = 500.0
        p[4, 1] = 3e3  # shear across the lattice
        load_pressure(lat, mech, p)
        its = mech.solve()
    finally:
        opts.delValue("mech_snes_test_jacobian")
        opts.delValue("mech_snes_test_err")
    out = capfd.readouterr().out
    # PETSc also tests the preconditioning matrix, which leaves out the shear-normal terms
    # on purpose: only the Jacobian's own blocks count.
    blocks = out.split("---------- Testing Jacobian -------------")[1:]
    ratios = [float(PETSC_RATIO.search(b.split("for preconditioner")[0]).group(1))
              for b in blocks]
    assert len(ratios) >= max(its, 1), out
    assert max(ratios) < 1e-5, out
    assert np.max(np.abs(mech.problem.shear[2])) > 0.0  # the shear-normal terms were tested


def test_jacobian_matches_finite_differences_and_is_not_symmetric(problem):
    lat, mech = problem(4, 4)
    n = 2 * 5 * 5
    rng = np.random.default_rng(1)
    x = mech.u.duplicate()
    x0 = rng.uniform(-0.3 * H0, 0.3 * H0, size=n)
    x.setArray(x0)
    mech.force[:, 1:4, 1:4] = rng.uniform(-0.1 * F0, 0.1 * F0, size=(2, 3, 3))
    mech.snes.computeJacobian(x, mech.problem.J, mech.problem.P)
    Jd = mech.problem.J.convert("dense").getDenseArray().copy()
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
    fixed = np.zeros((2, 5, 5), dtype=bool)
    fixed[:, [0, 4], :] = True
    fixed[:, :, [0, 4]] = True
    free = ~fixed.ravel(order="F")
    Jd_no_stab = Jd - np.diag(np.where(free, 1e-6 * K0, 0.0))
    assert np.linalg.norm(Jd_no_stab - Jfd) / np.linalg.norm(Jd) < 1e-8
    # the secant tangential law is not the gradient of an energy: the Jacobian is not
    # symmetric (the shear-normal terms act on one side only)
    assert np.linalg.norm(Jd - Jd.T) / np.linalg.norm(Jd) > 1e-3
    # the preconditioning matrix is its symmetric part without those terms
    Pd = mech.problem.P.convert("dense").getDenseArray()
    np.testing.assert_allclose(Pd, Pd.T, rtol=0, atol=1e-12 * np.abs(Pd).max())


def test_normal_contacts_keep_three_entries_a_row(problem):
    _, mech = problem(6, 6, contact="normal")
    assert mech.problem.J.getInfo()["nz_allocated"] <= 3 * 2 * 49
    assert mech.problem.P is mech.problem.J


# ---------------------------------------------------------------------- 6. ranks


@pytest.mark.mpi
def test_mindlin_runs_give_the_same_answer_on_one_and_two_ranks(tmp_path):
    # A soft, coupled run in which contacts open (test_parallel.py's case, softer: 3 - 10
    # contacts open in its first 8 steps): the Mindlin solid on 1 rank (Cholesky of the
    # preconditioning matrix) and 2 (redundant Cholesky).
    import h5py
    from conftest import run_cli

    args = ["run", "runs/cases/small.toml", "--set", "Nx=16", "--set", "Ny=14", "--set",
            "lam=0.4", "--set", "seed=5", "--set", "q=1e-7", "--set", "E_star=10e3",
            "--set", "snapshot_pv=0", "--set", "contact=mindlin", "--set", "max_steps=8",
            "--set", "snapshot_precision=float64",
            "--progress", "0"]
    out = {}
    for n in (1, 2):
        path = tmp_path / f"m{n}.h5"
        # GMRES makes many more reductions than the axial model's single CG iteration: on
        # an oversubscribed machine each costs a time slice (minutes for the whole run)
        run_cli([*args, "--out", str(path)], np=n, timeout=900)
        with h5py.File(path, "r") as f:
            last = f["snapshots"][sorted(f["snapshots"])[-1]]
            out[n] = dict({k: f["timeseries"][k][...] for k in ("P_inj", "u_max", "n_open")},
                          u=last["u"][...], steps=f["summary"].attrs["steps"],
                          contact=f["config"].attrs["contact"])
    assert out[1]["contact"] == "mindlin" and out[1]["n_open"].max() > 0
    assert out[1]["steps"] == out[2]["steps"]
    for k in ("P_inj", "u_max"):
        np.testing.assert_allclose(out[2][k], out[1][k], rtol=1e-7, err_msg=k)
    # GMRES stops at 1e-12 relative and the factors differ in ordering, so a node at a
    # contact or slip threshold lands 3e-11 m apart: within 1e-6 h0, far inside what the
    # coupling tolerance resolves (1e-6 rbar on radii is ~1e-9 m of contraction)
    np.testing.assert_allclose(out[2]["u"], out[1]["u"], rtol=0, atol=1e-6 * H0)


def test_critical_point_line_search_fallback_leaves_the_options_as_they_were(problem):
    # The fallback after a stalled backtracking line search (MechanicsProblem.solve) goes
    # through the options database (petsc4py 3.18 has no line-search object).
    lat, mech = problem(6, 6)
    load_pressure(lat, mech, disk(6, 2, 1e3)[lat.I, lat.J])
    mech._solve_with_linesearch("cp")
    assert mech.snes.getConvergedReason() > 0
    assert not PETSc.Options("mech_").hasName("snes_linesearch_type")
    u = displacements(lat, mech)
    mech.u.set(0.0)
    mech.solve()  # back on bt: the same equilibrium
    np.testing.assert_allclose(displacements(lat, mech), u, rtol=0,
                               atol=1e-8 * np.abs(u).max())
