"""Pure lattice physics of MODEL.md: small vectorised functions the solvers and tests share.

Every function works elementwise on numpy arrays (or scalars) and has no state.
"""

import numpy as np

__all__ = [
    "pore_volume",
    "effective_viscosity",
    "conductance",
    "entry_pressure",
    "hertz_force",
    "hertz_stiffness",
    "radius_from_contraction",
    "radius_rate",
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


def hertz_force(h, E_star, a):
    """Hertzian contact force ``(4/3) E* sqrt(a/2) h^(3/2)`` for ``h > 0``, 0 for open contacts.

    Parameters
    ----------
    h : array_like
        Contraction of the spring (m); ``h <= 0`` is an open contact.
    E_star : float
        Effective modulus (Pa).
    a : float
        Particle radius (m).

    Returns
    -------
    ndarray
        Compressive force (N), pushing the two nodes apart.
    """
    hp = np.maximum(np.asarray(h, dtype=float), 0.0)
    return (4.0 / 3.0) * E_star * np.sqrt(0.5 * a) * hp * np.sqrt(hp)


def hertz_stiffness(h, E_star, a):
    """Tangent stiffness ``dF/dh = 2 E* sqrt(a h / 2)`` (0 for open contacts).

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
        Stiffness (N/m).
    """
    hp = np.maximum(np.asarray(h, dtype=float), 0.0)
    return 2.0 * E_star * np.sqrt(0.5 * a * hp)


def hertz_force_stiffness(h, E_star, a):
    """:func:`hertz_force` and :func:`hertz_stiffness` together, with one square root.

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
        Force (N) and tangent stiffness (N/m).
    """
    hp = np.maximum(np.asarray(h, dtype=float), 0.0)
    K = 2.0 * E_star * np.sqrt(0.5 * a * hp)
    # F = (4/3) E* sqrt(a/2) h^(3/2) = (2/3) K h
    return (2.0 / 3.0) * K * hp, K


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


def radius_rate(h, a):
    """``dr/dh = -(1 - eps) / (2 sqrt(1 + (1 - eps)^2))`` with ``eps = h/(2a)`` (Eq. 6).

    Parameters
    ----------
    h : array_like
        Contraction (m).
    a : float
        Particle radius (m).

    Returns
    -------
    ndarray
        Derivative of the throat radius with respect to the contraction.
    """
    e = 1.0 - np.asarray(h, dtype=float) / (2.0 * a)
    return -e / (2.0 * np.sqrt(1.0 + e * e))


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
