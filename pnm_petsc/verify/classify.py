"""Pattern classes from measured indicators, and the Lenormand et al. (1988) domains.

The domains are the approximate polygons of :mod:`pnm_petsc.post.plotting_regimes`.
"""

import math

import numpy as np

from ..post.plotting_io import PATTERNS, S_COMPACT
from ..post.plotting_regimes import LENORMAND_1988

__all__ = ["IP_OVERLAP_CAPILLARY", "BOUNDARY_COMPACT", "classify", "lenormand_domain", "agrees",
           "DOMAIN_OF"]

#: Overlap with the invasion-percolation cluster of the same network above which a
#: non-compact pattern is capillary fingering.
IP_OVERLAP_CAPILLARY = 0.5
#: A pattern with fewer than this fraction of its invaded pores on the front is compact
#: (a disk of radius R pores has about 2 / R; a fractal cluster nearly all of them).
BOUNDARY_COMPACT = 0.5
#: The Lenormand domain each pattern class belongs to.
DOMAIN_OF = {"compact": "stable displacement", "viscous fingering": "viscous fingering",
             "capillary fingering": "capillary fingering"}


def classify(ind):
    """Pattern class of one run from its indicators (a pure function).

    Parameters
    ----------
    ind : mapping
        ``S_p`` (saturation at percolation), ``boundary`` (fraction of the invaded pores
        with a non-invaded neighbour, :func:`.measures.boundary_fraction`; optional) and
        ``ip_overlap`` (overlap with the invasion-percolation cluster of the same network,
        :func:`.measures.ip_overlap`).

    Returns
    -------
    str
        ``"compact"`` if ``S_p`` > 0.5 (:data:`pnm_petsc.post.plotting_io.S_COMPACT`) or
        ``boundary`` < :data:`BOUNDARY_COMPACT`, else ``"capillary fingering"`` if
        ``ip_overlap`` >= :data:`IP_OVERLAP_CAPILLARY`, else ``"viscous fingering"`` (one of
        :data:`pnm_petsc.post.plotting_io.PATTERNS`).
    """
    s = float(ind.get("S_p", float("nan")))
    b = float(ind.get("boundary", float("nan")))
    if (math.isfinite(s) and s > S_COMPACT) or (math.isfinite(b) and b < BOUNDARY_COMPACT):
        return PATTERNS[0]
    ov = float(ind.get("ip_overlap", float("nan")))
    if math.isfinite(ov) and ov >= IP_OVERLAP_CAPILLARY:
        return PATTERNS[2]
    return PATTERNS[1]


def _inside(poly, x, y):
    """Ray casting: is ``(x, y)`` inside the closed polygon ``poly``?"""
    p = np.asarray(poly, dtype=float)
    x0, y0 = p[:, 0], p[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    cross = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return bool(np.count_nonzero(cross & (x < xc)) % 2)


def lenormand_domain(log_mo, log_ca, domains=None):
    """The Lenormand et al. (1988) domain holding ``(log10 M, log10 Ca)``, or None.

    Parameters
    ----------
    log_mo, log_ca : float
    domains : dict, optional
        ``name -> polygon``; default :data:`pnm_petsc.post.plotting_regimes.LENORMAND_1988`.

    Returns
    -------
    str or None
        None in the transition zones between domains (and off the diagram).
    """
    if not (math.isfinite(log_mo) and math.isfinite(log_ca)):
        return None
    for name, poly in (domains or LENORMAND_1988).items():
        if _inside(poly, log_mo, log_ca):
            return name
    return None


def agrees(pattern, domain):
    """True/False whether a pattern class matches a domain; None outside every domain."""
    if domain is None:
        return None
    return DOMAIN_OF.get(pattern) == domain
