"""Pure lattice physics of MODEL.md: small vectorised functions the solvers and tests share.

Every function works elementwise on numpy arrays (or scalars) and has no state.
"""

import numpy as np

__all__ = [
    "pore_volume",
    "deformed_pore_volume",
    "deformed_pore_volume_gradient",
    "effective_viscosity",
    "conductance",
    "entry_pressure",
    "meniscus_drive",
    "meniscus_flux",
    "meniscus_source",
    "plain_flux",
    "hertz_force_stiffness",
    "mindlin_ratio",
    "shear_modulus_star",
    "mindlin_stiffness",
    "mindlin_force",
    "skeletal_force",
    "radius_from_contraction",
    "e_star_from",
    "uniform_from_index",
]


def pore_volume(a, D):
    """Pore volume ``Vp = 4 a^2 D (1 - pi/6)`` (MODEL.md section 1).

    Parameters
    ----------
    a : float
        Particle radius (m).
    D : float
        Cell depth (m).

    Returns
    -------
    float
        The void of a ``2a x 2a x D`` box around one particle (m^3).
    """
    return 4.0 * a * a * D * (1.0 - np.pi / 6.0)


def _diagonals(du, a):
    """The diagonals SW->NE and SE->NW of every cell from corner-node displacements."""
    ux, uy = du[0], du[1]
    d1x = 2.0 * a + ux[1:, 1:] - ux[:-1, :-1]
    d1y = 2.0 * a + uy[1:, 1:] - uy[:-1, :-1]
    d2x = -2.0 * a + ux[:-1, 1:] - ux[1:, :-1]
    d2y = 2.0 * a + uy[:-1, 1:] - uy[1:, :-1]
    return d1x, d1y, d2x, d2y


def deformed_pore_volume(du, a, D):
    """The void of each deformed cell (``pore_volume = "deformed"``, docs/model-notes.md
    note 18).

    The quadrilateral of the four particle centres, ``A = (d1 x d2) / 2`` with ``d1`` the
    diagonal SW -> NE and ``d2`` the diagonal SE -> NW, times the depth, less the
    particles' share of MODEL.md's box (``4 a^2 D pi / 6``, rigid grains):
    ``V = Vp + D (A - 4 a^2)``, so ``V = Vp`` at ``u = 0`` and a rigid motion of the four
    particles changes nothing to first order (a translation exactly).

    Parameters
    ----------
    du : ndarray
        Corner-node displacements ``(2, nx + 1, ny + 1)`` (m): node ``(k, l)`` is the
        lower-left corner of cell ``(k, l)``.
    a, D : float
        Particle radius and cell depth (m).

    Returns
    -------
    ndarray
        ``(nx, ny)`` pore volumes (m^3).
    """
    d1x, d1y, d2x, d2y = _diagonals(du, a)
    area = 0.5 * (d1x * d2y - d1y * d2x)
    return pore_volume(a, D) + D * (area - 4.0 * a * a)


def deformed_pore_volume_gradient(du, a, D):
    """``dV / du`` of :func:`deformed_pore_volume` at each corner of each cell.

    At ``u = 0`` the gradient at a corner is ``a D`` along the diagonal from the pore
    centre to that node: MODEL.md section 6's pore-pressure force on a node is ``p dV/du``
    of the undeformed cells (the force is the virtual work of the pore pressure).

    Parameters
    ----------
    du : ndarray
        Corner-node displacements ``(2, nx + 1, ny + 1)`` (m).
    a, D : float
        Particle radius and cell depth (m).

    Returns
    -------
    dict
        ``{"SW", "SE", "NE", "NW"}`` -> ``(2, nx, ny)``: the derivative of each cell's
        volume with respect to ``(ux, uy)`` of that corner (m^2).
    """
    d1x, d1y, d2x, d2y = _diagonals(du, a)
    h = 0.5 * D
    ne = np.stack([h * d2y, -h * d2x])  # dA/d(d1), d1 = NE - SW
    nw = np.stack([-h * d1y, h * d1x])  # dA/d(d2), d2 = NW - SE
    return {"NE": ne, "SW": -ne, "NW": nw, "SE": -nw}


def effective_viscosity(s_i, s_j, mu_in, mu_def):
    """Throat viscosity ``alpha mu_in + (1 - alpha) mu_def`` with ``alpha = (s_i + s_j) / 2``.

    Parameters
    ----------
    s_i, s_j : array_like
        Invading-fluid fractions of the two pores (for an outlet throat pass ``s_j = s_i``).
    mu_in, mu_def : float
        Invading and defending viscosities (Pa s).

    Returns
    -------
    ndarray
        Effective viscosity (Pa s).
    """
    alpha = 0.5 * (np.asarray(s_i, dtype=float) + s_j)
    return alpha * mu_in + (1.0 - alpha) * mu_def


def conductance(r, mu_eff, length):
    """Hagen-Poiseuille throat conductance ``g = pi r^4 / (8 mu_eff l)``.

    Parameters
    ----------
    r : array_like
        Throat radius (m).
    mu_eff : array_like
        Effective viscosity (Pa s); 0 gives ``inf`` (an inviscid throat).
    length : float
        Throat length ``l = 2a`` (m).

    Returns
    -------
    ndarray
        Conductance (m^3 / (Pa s)).
    """
    r = np.asarray(r, dtype=float)
    with np.errstate(divide="ignore"):
        return np.pi * r**4 / (8.0 * np.asarray(mu_eff, dtype=float) * length)


def entry_pressure(r, sigma, theta=0.0):
    """Young-Laplace entry pressure ``Pc = 2 sigma cos(theta) / r``.

    Parameters
    ----------
    r : array_like
        Throat radius (m), positive.
    sigma : float
        Interfacial tension (N/m).
    theta : float, optional
        Contact angle (rad).

    Returns
    -------
    ndarray
        Entry pressure (Pa).
    """
    return 2.0 * sigma * np.cos(theta) / np.asarray(r, dtype=float)


def meniscus_drive(dp, Pc):
    """What drives a meniscus beyond its entry pressure: ``dp - Pc`` (MODEL.md section 3).

    Positive: the meniscus flows; negative: it holds. The pressure solver decides the
    active set from its sign (with a tolerance band, MODEL.md section 4).

    Parameters
    ----------
    dp : array_like
        Pressure difference ``p_i - p_j`` from the invaded pore ``i`` to the other (Pa).
    Pc : array_like
        Entry pressure of the throat (Pa).

    Returns
    -------
    ndarray
        ``dp - Pc`` (Pa).
    """
    return np.asarray(dp, dtype=float) - Pc


def meniscus_flux(g, dp, Pc):
    """Flux through a meniscus throat, ``q = g max(0, p_i - p_j - Pc)`` (MODEL.md section 3).

    The continuous Washburn form: nothing until the pressure difference exceeds the entry
    pressure, then the excess drives viscous flow. Drainage only: a meniscus never carries
    flux back into the invaded pore.

    Parameters
    ----------
    g : array_like
        Throat conductance (m^3 / (Pa s)), see :func:`conductance`.
    dp : array_like
        Pressure difference ``p_i - p_j`` from the invaded pore ``i`` to the other (Pa).
    Pc : array_like
        Entry pressure (Pa), see :func:`entry_pressure`.

    Returns
    -------
    ndarray
        Flux from the invaded pore into the other (m^3/s), ``>= 0`` for ``g >= 0``.
    """
    return g * np.maximum(meniscus_drive(dp, Pc), 0.0)


def meniscus_source(g, Pc):
    """The capillary part of a flowing meniscus's flux, ``g Pc`` (MODEL.md section 3).

    On a flowing meniscus ``meniscus_flux(g, dp, Pc) = plain_flux(g, dp) -
    meniscus_source(g, Pc)``: the linear form the pressure solve assembles (a plain throat
    with this source moved to the right-hand side), and the part of the injected flow that
    does not scale with ``P_inj``.

    Parameters
    ----------
    g : array_like
        Throat conductance (m^3 / (Pa s)).
    Pc : array_like
        Entry pressure (Pa).

    Returns
    -------
    ndarray
        ``g Pc`` (m^3/s).
    """
    return g * Pc


def plain_flux(g, dp):
    """Flux through a plain throat (both pores invaded or neither), ``q = g (p_i - p_j)``.

    An outlet throat is a plain throat to the reservoir at ``p = 0``: pass ``dp = p_i``.

    Parameters
    ----------
    g : array_like
        Throat conductance (m^3 / (Pa s)).
    dp : array_like
        Pressure difference ``p_i - p_j`` (Pa).

    Returns
    -------
    ndarray
        Flux from ``i`` to ``j`` (m^3/s), either sign.
    """
    return g * np.asarray(dp, dtype=float)


def hertz_force_stiffness(h, E_star, a):
    """Hertzian contact force and its tangent stiffness (MODEL.md section 6, Eq. 4).

    ``F = (4/3) E* sqrt(a/2) h^(3/2)`` and ``K = dF/dh = 2 E* sqrt(a h / 2)`` for ``h > 0``,
    both 0 for open contacts (``h <= 0``). The one definition of the Hertz law: the solid's
    residual, its Jacobian and its reference stiffness ``K(h0)`` use it.

    Parameters
    ----------
    h : array_like
        Contraction (m); ``nan`` (no spring) gives ``nan``.
    E_star : float
        Effective modulus (Pa).
    a : float
        Particle radius (m).

    Returns
    -------
    F, K : ndarray
        Compressive force (N), pushing the two nodes apart, and tangent stiffness (N/m).
    """
    hp = np.maximum(np.asarray(h, dtype=float), 0.0)
    K = 2.0 * E_star * np.sqrt(0.5 * a * hp)
    # F = (4/3) E* sqrt(a/2) h^(3/2) = (2/3) K h: one square root for both
    return (2.0 / 3.0) * K * hp, K


def hertz_energy(h, E_star, a):
    """Elastic energy stored in a Hertzian contact, ``W = (8/15) E* sqrt(a/2) h^(5/2)``.

    The integral of :func:`hertz_force_stiffness`'s force over the contraction (0 for open
    contacts), so that the axial solid's residual is the gradient of the sum of ``W`` minus
    the work of the pore-pressure forces: the objective of its line search.

    Parameters
    ----------
    h : array_like
        Contraction (m).
    E_star : float
        Effective modulus (Pa).
    a : float
        Particle radius (m).

    Returns
    -------
    ndarray
        Energy (J).
    """
    hp = np.maximum(np.asarray(h, dtype=float), 0.0)
    return (8.0 / 15.0) * E_star * np.sqrt(0.5 * a) * hp * hp * np.sqrt(hp)


def mindlin_ratio(nu):
    """``K_t / K_n = 2 (1 - nu) / (2 - nu)`` of two identical grains (Mindlin, no slip).

    Parameters
    ----------
    nu : array_like
        Poisson's ratio of the grains.

    Returns
    -------
    ndarray
        The ratio of the tangential to the normal contact stiffness at the same contact
        radius (6/7 at ``nu = 0.25``, 1 at ``nu = 0``).
    """
    nu = np.asarray(nu, dtype=float)
    return 2.0 * (1.0 - nu) / (2.0 - nu)


def shear_modulus_star(E_star, nu):
    """Effective shear modulus ``G*`` of two identical grains from ``E*`` and ``nu``.

    ``G* = G / (2 (2 - nu))`` with ``G = E / (2 (1 + nu))`` and ``E = 2 (1 - nu^2) E*``,
    i.e. ``G* = E* (1 - nu) / (2 (2 - nu))``, so that ``8 G* a_c / (2 E* a_c)`` is
    :func:`mindlin_ratio`.

    Parameters
    ----------
    E_star : float
        Effective (normal) modulus ``E* = E / (2 (1 - nu^2))`` (Pa).
    nu : float
        Poisson's ratio of the grains.

    Returns
    -------
    float
        ``G*`` (Pa).
    """
    return E_star * (1.0 - nu) / (2.0 * (2.0 - nu))


def mindlin_stiffness(h, E_star, a, nu):
    """No-slip Mindlin tangential stiffness ``K_t = 8 G* a_c`` and its derivative in ``h``.

    ``a_c = sqrt(a h / 2)`` is the Hertz contact radius of two spheres of radius ``a``
    pressed together by ``h`` (so that ``K_n = 2 E* a_c`` is MODEL.md's Eq. 4); both are 0
    for open contacts (``h <= 0``). ``dK_t/dh = K_t / (2 h)`` grows as ``h^(-1/2)`` as a
    contact opens: the Jacobian's shear-normal terms, not the force, carry that singularity
    (``T = K_t delta`` itself goes to 0 continuously).

    Parameters
    ----------
    h : array_like
        Contraction (m); ``nan`` (no spring) gives ``nan``.
    E_star : float
        Effective modulus (Pa).
    a : float
        Particle radius (m).
    nu : float
        Poisson's ratio of the grains.

    Returns
    -------
    K_t, dK_t : ndarray
        Tangential stiffness (N/m) and ``dK_t/dh`` (N/m^2).
    """
    h = np.asarray(h, dtype=float)
    closed = h > 0.0
    hp = np.where(closed, h, 1.0)
    K_t = 8.0 * shear_modulus_star(E_star, nu) * np.sqrt(0.5 * a * hp)
    dK_t = np.where(closed, K_t / (2.0 * hp), 0.0)
    K_t = np.where(closed, K_t, 0.0)
    nan = np.isnan(h)
    if nan.any():
        K_t, dK_t = np.where(nan, np.nan, K_t), np.where(nan, np.nan, dK_t)
    return K_t, dK_t


def mindlin_force(h, delta, E_star, a, nu, mu_f):
    """Tangential contact force with Mindlin's partial slip and Coulomb's limit ``mu_f F_n``.

    The Mindlin-Cattaneo curve of a contact sheared monotonically at constant normal load,
    written in the current contraction ``h`` and the total tangential displacement
    ``delta`` (README model note 12): with ``x = |delta| / delta_s`` and the sliding
    displacement ``delta_s = mu_f h / (K_t0 / K_n)``,

    ``T = sign(delta) mu_f F_n (1 - (1 - x)^(3/2))`` for ``x < 1``, ``sign(delta) mu_f F_n``
    beyond (full slip), where ``F_n`` is the Hertz force and ``K_t0 = 8 G* a_c`` the no-slip
    stiffness (:func:`mindlin_stiffness`, the slope at ``delta = 0``). Its tangent
    stiffness is Mindlin's ``K_t0 (1 - |T| / (mu_f F_n))^(1/3)``; 0 on open contacts. All
    derivatives stay bounded (by ``K_t0`` and ``mu_f K_n``) as a contact opens, which the
    no-slip law ``K_t0(h) delta`` (``dT/dh ~ h^(-1/2)``) does not.

    Parameters
    ----------
    h : array_like
        Contraction (m); ``nan`` (no spring) gives ``nan``.
    delta : array_like
        Relative displacement across the contact axis (m).
    E_star : float
        Effective modulus (Pa).
    a : float
        Particle radius (m).
    nu : float
        Poisson's ratio of the grains.
    mu_f : float
        Friction coefficient, ``> 0``.

    Returns
    -------
    T : ndarray
        Tangential force (N), the sign of ``delta``: it resists the relative displacement.
    k_t : ndarray
        ``dT/d delta`` (N/m), in ``[0, K_t0]``.
    c : ndarray
        ``dT/dh`` at fixed ``delta`` (N/m^2): ``sign(delta) mu_f K_n (1 - (1 - x)^(1/2))``.
    """
    h = np.asarray(h, dtype=float)
    delta = np.asarray(delta, dtype=float)
    F_n, K_n = hertz_force_stiffness(h, E_star, a)
    closed = h > 0.0
    # delta_s = mu_f h / ratio; x = |delta| / delta_s (inf where open: full slip of nothing)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(closed, np.abs(delta) * mindlin_ratio(nu) / (mu_f * np.where(closed, h,
                                                                                   1.0)),
                     np.inf)
    slip = x >= 1.0
    # log1p / expm1: exact for small x, where 1 - (1 - x)^p would cancel
    lg = np.log1p(-np.where(slip, 0.0, x))
    sign = np.sign(delta)
    T = sign * mu_f * F_n * np.where(slip, 1.0, -np.expm1(1.5 * lg))
    K_t0 = mindlin_ratio(nu) * K_n
    k_t = np.where(np.isnan(h), np.nan, np.where(slip, 0.0, K_t0 * np.exp(0.5 * lg)))
    c = sign * mu_f * K_n * np.where(slip, 1.0, -np.expm1(0.5 * lg))
    return T, k_t, c


def skeletal_force(E_star, a, h0):
    """The skeletal force scale ``Fsk = (4/3) E* (a/2)^(1/2) h0^(3/2)``, the Hertz force at ``h0``.

    The publication's ``F_sk``: the force every contact carries in the initial confinement,
    the scale of the dimensionless forces ``Fs/Fsk`` and ``Fc/Fsk`` (MODEL.md section 9)
    and of the solid's force tolerances. Equal to the force of :func:`hertz_force_stiffness`
    at ``h = h0`` up to round-off; this scalar form is the one the recorded ``Fs_Fsk`` and
    ``Fc_Fsk`` use.

    Parameters
    ----------
    E_star : float
        Effective modulus (Pa).
    a : float
        Particle radius (m).
    h0 : float
        Initial contraction (m), positive.

    Returns
    -------
    float
        ``Fsk`` (N).
    """
    return (4.0 / 3.0) * E_star * np.sqrt(a / 2.0) * h0**1.5


def radius_from_contraction(r0, h, h0, a):
    """Throat radius from its spring, the exact integral of the publication's Eq. 6.

    ``r = r0 + a [sqrt(1 + (1 - h/(2a))^2) - sqrt(1 + (1 - h0/(2a))^2)]``; the same rule holds
    for open contacts (``h < 0`` widens the throat).

    Parameters
    ----------
    r0 : array_like
        Initial radius at contraction ``h0`` (m).
    h : array_like
        Current contraction (m).
    h0 : float
        Initial contraction (m).
    a : float
        Particle radius (m).

    Returns
    -------
    ndarray
        Throat radius (m).
    """
    e = 1.0 - np.asarray(h, dtype=float) / (2.0 * a)
    e0 = 1.0 - h0 / (2.0 * a)
    return r0 + a * (np.sqrt(1.0 + e * e) - np.sqrt(1.0 + e0 * e0))


def e_star_from(E, nu):
    """Effective modulus ``E* = E / (2 (1 - nu^2))`` of two identical spheres.

    Parameters
    ----------
    E : float
        Young's modulus (Pa).
    nu : float
        Poisson's ratio.

    Returns
    -------
    float
        ``E*`` (Pa).
    """
    return E / (2.0 * (1.0 - nu * nu))


_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _mix64(z):
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def uniform_from_index(seed, index):
    """Uniform numbers on ``[0, 1)`` that depend only on ``(seed, index)``.

    A counter-based generator (SplitMix64 with a hashed seed as its starting state, the global
    index as its counter), so every rank draws the values of its own edges and a realization
    is the same on any number of ranks.

    Parameters
    ----------
    seed : int
        Realization seed, ``0 <= seed < 2**63``.
    index : array_like of int
        Global indices.

    Returns
    -------
    ndarray
        Floats in ``[0, 1)``, the shape of ``index``.
    """
    idx = np.asarray(index, dtype=np.uint64)
    with np.errstate(over="ignore"):
        key = _mix64(np.uint64(seed) + _GOLDEN)
        z = _mix64(key + (idx + np.uint64(1)) * _GOLDEN)
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)
