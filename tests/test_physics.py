"""Tests for the pure functions of pnm_petsc.model.physics against hand and analytic values."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from pnm_petsc.model.physics import (
    conductance,
    e_star_from,
    effective_viscosity,
    entry_pressure,
    hertz_force_stiffness,
    meniscus_drive,
    meniscus_flux,
    mindlin_force,
    mindlin_ratio,
    mindlin_stiffness,
    plain_flux,
    pore_volume,
    radius_from_contraction,
    shear_modulus_star,
    skeletal_force,
    uniform_from_index,
)

pytestmark = pytest.mark.unit

A = 1e-3  # particle radius (m)
H0 = A / 10.0  # initial contraction (m)
E_STAR = 500e3  # effective modulus (Pa)


# ---------------------------------------------------------------------- transport


def test_conductance_hand_value():
    # r = 0.5 mm, mu = 1e-3 Pa s, l = 2 mm:
    # pi * 6.25e-14 / (8 * 1e-3 * 2e-3) = pi * 6.25e-14 / 1.6e-5 = pi * 3.90625e-9
    g = conductance(0.5e-3, 1e-3, 2e-3)
    assert g == pytest.approx(math.pi * 3.90625e-9, rel=1e-14)
    # r^4 scaling and 1/mu scaling, elementwise
    g2 = conductance(np.array([1e-3, 0.5e-3]), np.array([1e-3, 2e-3]), 2e-3)
    assert g2[0] == pytest.approx(16.0 * math.pi * 3.90625e-9, rel=1e-14)
    assert g2[1] == pytest.approx(0.5 * math.pi * 3.90625e-9, rel=1e-14)


def test_conductance_inviscid_is_infinite():
    g = conductance(np.array([1e-4, 2e-4]), np.array([0.0, 1e-3]), 2e-3)
    assert np.isinf(g[0]) and g[0] > 0
    assert np.isfinite(g[1])
    assert np.isinf(conductance(1e-4, 0.0, 2e-3))


def test_effective_viscosity_alpha_rule():
    mu_in, mu_def = 1e-3, 0.5
    assert effective_viscosity(1.0, 1.0, mu_in, mu_def) == pytest.approx(mu_in, rel=1e-15)
    assert effective_viscosity(0.0, 0.0, mu_in, mu_def) == pytest.approx(mu_def, rel=1e-15)
    # s_i = 1, s_j = 0 -> alpha = 1/2: (1e-3 + 0.5) / 2 = 0.2505
    assert effective_viscosity(1.0, 0.0, mu_in, mu_def) == pytest.approx(0.2505, rel=1e-14)
    # s_i = 0.5, s_j = 0 -> alpha = 1/4: 0.25e-3 + 0.375 = 0.37525
    mixed = effective_viscosity(np.array([0.5, 0.2]), np.array([0.0, 0.6]), mu_in, mu_def)
    assert mixed[0] == pytest.approx(0.37525, rel=1e-14)
    # alpha = 0.4: 0.4e-3 + 0.3 = 0.3004
    assert mixed[1] == pytest.approx(0.3004, rel=1e-14)
    # symmetric in (s_i, s_j)
    assert effective_viscosity(0.2, 0.7, mu_in, mu_def) == pytest.approx(
        effective_viscosity(0.7, 0.2, mu_in, mu_def), rel=1e-15)


def test_entry_pressure_hand_values():
    # 2 * 0.03 / 1e-4 = 600 Pa
    assert entry_pressure(1e-4, 0.03) == pytest.approx(600.0, rel=1e-14)
    assert entry_pressure(1e-4, 0.03, 0.0) == pytest.approx(600.0, rel=1e-14)
    # cos(pi/3) = 1/2 -> 300 Pa
    assert entry_pressure(1e-4, 0.03, math.pi / 3) == pytest.approx(300.0, rel=1e-12)
    pc = entry_pressure(np.array([1e-4, 2e-4, 5e-4]), 0.072)
    np.testing.assert_allclose(pc, [1440.0, 720.0, 288.0], rtol=1e-14)


def test_meniscus_flux_holds_below_entry_pressure_and_is_linear_past_it():
    g, pc = 2e-9, 600.0
    dp = np.array([-1e3, 0.0, 599.0, 600.0, 601.0, 1600.0])
    # q = g max(0, dp - Pc): nothing up to Pc, then g (dp - Pc)
    np.testing.assert_array_equal(meniscus_flux(g, dp, pc),
                                  [0.0, 0.0, 0.0, 0.0, g * 1.0, g * 1000.0])
    np.testing.assert_array_equal(meniscus_drive(dp, pc), dp - pc)
    # elementwise in g and Pc too; sigma = 0 (Pc = 0) conducts whenever dp > 0
    got = meniscus_flux(np.array([1.0, 2.0, 3.0]), np.array([5.0, 5.0, -5.0]),
                        np.array([0.0, 4.0, 0.0]))
    np.testing.assert_array_equal(got, [5.0, 2.0, 0.0])


def test_plain_flux_is_ohmic_both_ways():
    g = np.array([0.5, 2.0])
    np.testing.assert_array_equal(plain_flux(g, np.array([100.0, -100.0])), [50.0, -200.0])
    # the meniscus law with Pc = 0 agrees with it in the flowing direction
    assert meniscus_flux(1e-9, 100.0, 0.0) == plain_flux(1e-9, 100.0)


# ---------------------------------------------------------------------- Hertz contact


def hertz_force(h, E_star, a):
    return hertz_force_stiffness(h, E_star, a)[0]


def hertz_stiffness(h, E_star, a):
    return hertz_force_stiffness(h, E_star, a)[1]


def test_hertz_force_and_stiffness_hand_values_at_h0():
    # sqrt(a/2) = sqrt(5e-4); h0^1.5 = 1e-6; F = (4/3) 5e5 sqrt(5e-4) 1e-6
    sqrt_half_a = math.sqrt(5e-4)
    F_hand = 4.0 / 3.0 * 5e5 * sqrt_half_a * 1e-6
    assert F_hand == pytest.approx(0.01490711985, rel=1e-9)
    assert hertz_force(H0, E_STAR, A) == pytest.approx(F_hand, rel=1e-14)
    # K = 2 E* sqrt(a h / 2) = 1e6 * sqrt(5e-8)
    K_hand = 1e6 * math.sqrt(5e-8)
    assert K_hand == pytest.approx(223.60679775, rel=1e-10)
    assert hertz_stiffness(H0, E_STAR, A) == pytest.approx(K_hand, rel=1e-14)


def test_hertz_zero_for_open_contacts():
    h = np.array([0.0, -1e-9, -1e-4, -1.0])
    np.testing.assert_array_equal(hertz_force(h, E_STAR, A), 0.0)
    np.testing.assert_array_equal(hertz_stiffness(h, E_STAR, A), 0.0)
    assert hertz_force(0.0, E_STAR, A) == 0.0
    assert hertz_stiffness(-H0, E_STAR, A) == 0.0


@pytest.mark.parametrize("h", [1e-6, 1e-5, H0, 3e-4, 1e-3])
def test_hertz_stiffness_is_derivative_of_force(h):
    dh = 1e-4 * h
    fd = (hertz_force(h + dh, E_STAR, A) - hertz_force(h - dh, E_STAR, A)) / (2.0 * dh)
    assert hertz_stiffness(h, E_STAR, A) == pytest.approx(fd, rel=1e-7)


def test_skeletal_force_is_the_hertz_force_at_h0():
    # Fsk = (4/3) E* (a/2)^(1/2) h0^(3/2): 0.0149 N for case A (MODEL.md section 9)
    assert skeletal_force(E_STAR, A, H0) == pytest.approx(0.01490711985, rel=1e-9)
    for e_star, a, h0 in ((E_STAR, A, H0), (5e7, 2e-3, 1e-4), (2e9 / 1.82, 1.5e-4, 3e-5)):
        assert skeletal_force(e_star, a, h0) == pytest.approx(hertz_force(h0, e_star, a),
                                                              rel=1e-15)


# ---------------------------------------------------------------------- Mindlin contact


def test_mindlin_ratio_hand_values():
    # 2 (1 - nu) / (2 - nu): nu = 0 -> 1, 0.25 -> 1.5 / 1.75 = 6/7, 0.5 -> 1 / 1.5 = 2/3
    np.testing.assert_allclose(mindlin_ratio(np.array([0.0, 0.25, 0.5])),
                               [1.0, 6.0 / 7.0, 2.0 / 3.0], rtol=1e-15)


@pytest.mark.parametrize("nu", [0.0, 0.25, 0.3, 0.45])
def test_shear_modulus_star_from_the_grains_moduli(nu):
    # Identical grains: E* = E / (2 (1 - nu^2)), G = E / (2 (1 + nu)), G* = G / (2 (2 - nu))
    E = 1.7e6
    G = E / (2.0 * (1.0 + nu))
    assert shear_modulus_star(e_star_from(E, nu), nu) == pytest.approx(
        G / (2.0 * (2.0 - nu)), rel=1e-14)


def test_mindlin_stiffness_hand_value_and_ratio_to_hertz():
    # h0 = 1e-4, a = 1e-3: a_c = sqrt(5e-8) = 2.2360680e-4 m; nu = 0.25:
    # G* = 5e5 * 0.75 / 3.5 = 107142.857 Pa; K_t = 8 G* a_c = 191.6630 N/m
    Kt, dKt = mindlin_stiffness(H0, E_STAR, A, 0.25)
    assert Kt == pytest.approx(8.0 * 5e5 * 0.75 / 3.5 * math.sqrt(5e-8), rel=1e-14)
    assert Kt == pytest.approx(191.66297, rel=1e-7)
    assert dKt == pytest.approx(Kt / (2.0 * H0), rel=1e-14)
    h = np.array([1e-6, 3e-5, 1e-4, 5e-4])
    for nu in (0.0, 0.25, 0.4):
        Kt = mindlin_stiffness(h, E_STAR, A, nu)[0]
        Kn = hertz_force_stiffness(h, E_STAR, A)[1]
        np.testing.assert_allclose(Kt / Kn, mindlin_ratio(nu), rtol=1e-14)


@pytest.mark.parametrize("h", [2e-6, 5e-5, 1e-4, 3e-4])
def test_mindlin_stiffness_derivative_is_the_derivative(h):
    step = 1e-6 * h
    fd = (mindlin_stiffness(h + step, E_STAR, A, 0.25)[0]
          - mindlin_stiffness(h - step, E_STAR, A, 0.25)[0]) / (2 * step)
    assert mindlin_stiffness(h, E_STAR, A, 0.25)[1] == pytest.approx(fd, rel=1e-8)


def test_mindlin_force_small_displacement_is_the_no_slip_spring():
    Kt0 = mindlin_stiffness(H0, E_STAR, A, 0.25)[0]
    T, k_t, c = mindlin_force(H0, np.array([1e-12, -1e-12]), E_STAR, A, 0.25, 0.5)
    # partial slip softens by x / 4, x = delta / delta_s = 1.7e-8 here
    np.testing.assert_allclose(T, [Kt0 * 1e-12, -Kt0 * 1e-12], rtol=1e-8)
    np.testing.assert_allclose(k_t, Kt0, rtol=1e-8)
    # dT/dh -> dK_t0/dh delta = K_t0 delta / (2 h) at small delta
    np.testing.assert_allclose(c, [Kt0 * 1e-12 / (2 * H0), -Kt0 * 1e-12 / (2 * H0)],
                               rtol=1e-6)


def test_mindlin_force_hand_values_and_full_slip():
    # delta_s = mu_f h / (K_t0 / K_n) = 0.5 * 1e-4 * 7/6 = 5.8333e-5 m; at delta = delta_s / 2:
    # T = mu_f F_n (1 - 0.5^1.5) = 0.5 * 0.0149071 * 0.6464466 = 4.81832e-3 N
    F_n, K_n = hertz_force_stiffness(H0, E_STAR, A)
    ds = 0.5 * H0 * 7.0 / 6.0
    T, k_t, c = mindlin_force(H0, np.array([0.5 * ds, 2.0 * ds, -5.0 * ds]), E_STAR, A,
                              0.25, 0.5)
    assert T[0] == pytest.approx(0.5 * F_n * (1.0 - 0.5**1.5), rel=1e-13)
    assert T[0] == pytest.approx(4.81832e-3, rel=1e-5)
    assert k_t[0] == pytest.approx(6.0 / 7.0 * K_n * math.sqrt(0.5), rel=1e-13)
    assert c[0] == pytest.approx(0.5 * K_n * (1.0 - math.sqrt(0.5)), rel=1e-13)
    # full slip: |T| = mu_f F_n, no tangential stiffness, dT/dh = mu_f K_n
    np.testing.assert_allclose(T[1:], [0.5 * F_n, -0.5 * F_n], rtol=1e-14)
    np.testing.assert_array_equal(k_t[1:], [0.0, 0.0])
    np.testing.assert_allclose(c[1:], [0.5 * K_n, -0.5 * K_n], rtol=1e-14)


@pytest.mark.parametrize("h, delta", [(1e-4, 2e-5), (1e-4, -4e-5), (2e-6, 1e-7),
                                      (3e-5, 1e-9), (2e-6, 3e-6)])
def test_mindlin_force_derivatives_are_the_derivatives(h, delta):
    args = (E_STAR, A, 0.25, 0.5)
    _, k_t, c = mindlin_force(h, delta, *args)
    sd, sh = 1e-6 * abs(delta), 1e-7 * h
    fd_d = (mindlin_force(h, delta + sd, *args)[0] - mindlin_force(h, delta - sd, *args)[0])
    fd_h = (mindlin_force(h + sh, delta, *args)[0] - mindlin_force(h - sh, delta, *args)[0])
    assert k_t == pytest.approx(fd_d / (2 * sd), rel=1e-6, abs=1e-12)
    assert c == pytest.approx(fd_h / (2 * sh), rel=1e-6)


def test_mindlin_force_is_bounded_as_a_contact_opens():
    # T, dT/d delta and dT/dh all vanish with h: no h^(-1/2) as in K_t0(h) delta
    h = np.array([1e-6, 1e-8, 1e-10, 1e-12, 0.0, -1e-6])
    T, k_t, c = mindlin_force(h, 1e-5, E_STAR, A, 0.25, 0.5)
    F_n, K_n = hertz_force_stiffness(h, E_STAR, A)
    assert np.all(np.abs(T) <= 0.5 * F_n * (1 + 1e-14))
    assert np.all(np.abs(c) <= 0.5 * K_n * (1 + 1e-14))
    assert np.all(np.diff(np.abs(c)) <= 0) and c[-1] == 0.0 and T[-1] == 0.0
    assert np.all(k_t <= 6.0 / 7.0 * K_n)


def test_mindlin_stiffness_open_contact_and_missing_spring():
    Kt, dKt = mindlin_stiffness(np.array([0.0, -1e-5, np.nan]), E_STAR, A, 0.25)
    np.testing.assert_array_equal(Kt[:2], [0.0, 0.0])
    np.testing.assert_array_equal(dKt[:2], [0.0, 0.0])
    assert np.isnan(Kt[2]) and np.isnan(dKt[2])


# ---------------------------------------------------------------------- throat radius


def _eq6(h, a):
    """The publication's Eq. 6 written out: dr/dh = -(1-eps) / (2 sqrt(1 + (1-eps)^2))."""
    eps = h / (2.0 * a)
    return -(1.0 - eps) / (2.0 * math.sqrt(1.0 + (1.0 - eps) ** 2))


def test_radius_at_h0_is_r0():
    r0 = np.array([0.2e-3, 0.5e-3, 0.65e-3])
    np.testing.assert_allclose(radius_from_contraction(r0, H0, H0, A), r0, rtol=1e-15)
    assert radius_from_contraction(0.5e-3, H0, H0, A) == pytest.approx(0.5e-3, rel=1e-15)


@pytest.mark.parametrize("h", [-5e-4, -1e-4, 0.0, 5e-5, H0, 4e-4, 1.5e-3])
def test_radius_derivative_is_eq6(h):
    r0 = 0.5e-3
    dh = 1e-6 * A
    fd = (radius_from_contraction(r0, h + dh, H0, A)
          - radius_from_contraction(r0, h - dh, H0, A)) / (2.0 * dh)
    assert fd == pytest.approx(_eq6(h, A), rel=1e-7)


def test_radius_hand_values():
    r0 = 0.5e-3
    # h = 0: eps = 0 -> r = r0 + a (sqrt(2) - sqrt(1 + 0.95^2))
    expected = r0 + A * (math.sqrt(2.0) - math.sqrt(1.0 + 0.95**2))
    assert radius_from_contraction(r0, 0.0, H0, A) == pytest.approx(expected, rel=1e-13)
    # h = 2a: particles touching centre to centre -> r = r0 + a (1 - sqrt(1 + 0.95^2))
    expected = r0 + A * (1.0 - math.sqrt(1.0 + 0.95**2))
    assert radius_from_contraction(r0, 2 * A, H0, A) == pytest.approx(expected, rel=1e-13)


def test_opening_widens_and_closing_narrows():
    r0 = 0.5e-3
    h = np.array([-1e-3, -1e-4, 0.0, 0.5 * H0, H0, 2 * H0, 1e-3])
    r = radius_from_contraction(r0, h, H0, A)
    assert np.all(r[h < H0] > r0)
    assert np.all(r[h > H0] < r0)
    # strictly decreasing in h
    assert np.all(np.diff(r) < 0)


@pytest.mark.parametrize("h", [-8e-4, -2e-4, 0.0, 3e-5, 2.5e-4, 1e-3, 1.9e-3])
def test_radius_closed_form_is_integral_of_eq6(h):
    r0 = 0.5e-3
    integral, abserr = quad(_eq6, H0, h, args=(A,), epsabs=1e-20, epsrel=1e-13, limit=200)
    assert abserr < 1e-16
    expected = r0 + integral
    got = radius_from_contraction(r0, h, H0, A)
    assert abs(got - expected) <= 1e-12 * abs(expected)


# ---------------------------------------------------------------------- misc geometry


def test_e_star_from():
    # E = 1 MPa, nu = 0 -> 0.5 MPa; nu = 0.5 -> 1e6 / (2 * 0.75) = 666666.67
    assert e_star_from(1e6, 0.0) == pytest.approx(5e5, rel=1e-15)
    assert e_star_from(1e6, 0.5) == pytest.approx(1e6 / 1.5, rel=1e-15)
    assert e_star_from(2.0e9, 0.3) == pytest.approx(2.0e9 / 1.82, rel=1e-14)


def test_pore_volume_with_D_equal_2a():
    for a in (1e-3, 0.59e-3, 2.0):
        assert pore_volume(a, 2 * a) == pytest.approx((8.0 - 4.0 * math.pi / 3.0) * a**3,
                                                      rel=1e-14)
    # linear in D: the 2a x 2a x D box minus the sphere section
    assert pore_volume(1e-3, 1e-3) == pytest.approx(0.5 * (8.0 - 4.0 * math.pi / 3.0) * 1e-9,
                                                    rel=1e-14)


# ---------------------------------------------------------------------- counter-based RNG


def test_uniform_is_deterministic_and_in_unit_interval():
    idx = np.arange(100_000)
    u1 = uniform_from_index(7, idx)
    u2 = uniform_from_index(7, idx)
    np.testing.assert_array_equal(u1, u2)
    assert u1.shape == idx.shape and u1.dtype == np.float64
    assert np.all(u1 >= 0.0) and np.all(u1 < 1.0)
    # all distinct (53-bit values; a collision among 1e5 is ~1e-6 likely)
    assert np.unique(u1).size == idx.size


def test_uniform_depends_on_seed_and_index():
    idx = np.arange(1000)
    a = uniform_from_index(0, idx)
    b = uniform_from_index(1, idx)
    c = uniform_from_index(2**62 + 12345, idx)
    assert np.mean(a == b) < 0.01
    assert np.mean(a == c) < 0.01
    assert np.mean(b == c) < 0.01
    # consecutive indices give different values
    assert np.all(np.diff(a) != 0.0)
    # a scalar index works and matches the array entry
    assert float(uniform_from_index(3, 17)) == uniform_from_index(3, idx)[17]


def test_uniform_moments_and_lag1_correlation():
    u = uniform_from_index(42, np.arange(1_000_000))
    assert abs(u.mean() - 0.5) < 3e-3
    assert abs(u.var() - 1.0 / 12.0) < 3e-3
    x = u - u.mean()
    lag1 = np.dot(x[:-1], x[1:]) / np.dot(x, x)
    assert abs(lag1) < 5e-3  # ~ 1/sqrt(n) = 1e-3 for independent draws
    # roughly flat histogram: 10 bins of ~1e5, Poisson sd ~ 300
    counts, _ = np.histogram(u, bins=10, range=(0.0, 1.0))
    assert np.all(np.abs(counts - 100_000) < 2_000)


def test_uniform_slice_matches_bigger_draw():
    """Values depend on the global index alone: what makes a realization rank-independent."""
    full = uniform_from_index(5, np.arange(10_000))
    part = uniform_from_index(5, np.arange(3_000, 4_500))
    np.testing.assert_array_equal(part, full[3_000:4_500])
    scattered = np.array([9_999, 0, 4_242, 17, 17])
    np.testing.assert_array_equal(uniform_from_index(5, scattered), full[scattered])
    # a 2-D index array (as from a local block of a DMDA)
    block = np.arange(10_000).reshape(100, 100)[20:30, 40:55]
    np.testing.assert_array_equal(uniform_from_index(5, block), full[block])
