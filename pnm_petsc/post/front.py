"""How fast the invaded cluster's flowing front grows, from a run's invaded-pore counts.

While the cluster has fewer flowing menisci than ``fill_batch``, a step fills all of them
(README model note 3), so the pores a step measure the front: ``dI = a I^beta`` at ``I``
invaded pores, ``beta = 0.5`` for a compact front whose menisci all flow, less where fewer
flow as the cluster grows. Used by ``bench/`` (extrapolating capped runs) and
``runs/scale/summary.py``; numpy only.
"""

import numpy as np

#: Pores invaded before the first step (the inlet, MODEL.md section 2).
INLET_PORES = 4.0


def front_limited(invaded, fill_batch, start=INLET_PORES):
    """Mask of the steps that filled fewer than ``0.8 fill_batch`` pores (and some).

    Parameters
    ----------
    invaded : array_like
        Invaded pores after each step (``/timeseries/n_invaded``, or ``S N``).
    fill_batch : int
        The run's ``fill_batch``.
    start : float
        Invaded pores before the first step.

    Returns
    -------
    mask, before, dI : ndarray
        The mask, the invaded pores before each step and the pores each step invaded.
    """
    invaded = np.asarray(invaded, dtype=float)
    before = np.concatenate([[start], invaded[:-1]])
    dI = invaded - before
    return (dI > 0) & (dI < 0.8 * fill_batch), before, dI


def front_growth(invaded, fill_batch, start=INLET_PORES, beta_max=None, steps=None):
    """``(a, beta)`` of ``dI = a I^beta`` fitted on the later half of the front-limited steps.

    Parameters
    ----------
    invaded, fill_batch, start
        As for :func:`front_limited`.
    beta_max : float, optional
        Upper bound of ``beta`` (0.5: the compact front).
    steps : array_like of bool, optional
        Fit on these steps instead (all of them must be front-limited, else None).

    Returns
    -------
    tuple or None
        ``(a, beta)`` (log-log least squares, ``beta`` clipped to ``[0, beta_max]``), or
        None with fewer than 3 steps to fit on.
    """
    mask, before, dI = front_limited(invaded, fill_batch, start)
    if steps is not None:
        steps = np.asarray(steps, dtype=bool)
        if not np.all(mask[steps]):
            return None
        idx = np.flatnonzero(steps)
    else:
        front = np.flatnonzero(mask)
        idx = front[front.size // 2:]
    if idx.size < 3:
        return None
    x, y = np.log(np.maximum(before[idx], 1.0)), np.log(dI[idx])
    beta = float(np.polyfit(x, y, 1)[0]) if np.ptp(x) > 0 else 0.0
    beta = float(np.clip(beta, 0.0, np.inf if beta_max is None else beta_max))
    return float(np.exp(np.mean(y - beta * x))), beta
