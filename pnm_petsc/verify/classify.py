"""The Lenormand et al. (1988) domains and the agreement of a pattern class with them.

The domains are the approximate polygons of :mod:`pnm_petsc.post.plotting_regimes`. The
pattern classes themselves come from the package's one classifier,
:func:`pnm_petsc.post.patterns.classify_pattern` (the verification passes it the boundary
fraction and the overlap with the invasion-percolation cluster, :mod:`.measures`).
"""

import math

import numpy as np

from ..post.patterns import PATTERNS
from ..post.plotting_regimes import LENORMAND_1988

__all__ = ["lenormand_domain", "agrees", "DOMAIN_OF"]

#: The Lenormand domain each pattern class (:data:`pnm_petsc.post.patterns.PATTERNS`)
#: belongs to.
DOMAIN_OF = dict(zip(PATTERNS, ("stable displacement", "viscous fingering",
                                "capillary fingering"), strict=True))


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
