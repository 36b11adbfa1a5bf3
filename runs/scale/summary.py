"""The table of issue #15 item 1 from run files of ``run.sh``:
``python runs/scale/summary.py RUN.h5 [REFERENCE.h5]``.

For each run: status, steps, wall time (all parts of a restarted run), peak memory per
rank, ``S_p``, ``P_p``, ``P_avg``, and how the steps split between the front-limited start
(a step fills every filling pore, fewer than the batch) and the batches, with the exponent
``beta`` of the front's growth (``dI = a I^beta``). With a reference
(the same network at a finer step rule) also the comparison of verification check 7:
pattern overlap at percolation, ``|dS_p|``, ``|dP_avg| / P_avg`` and the ``P_inj(PV)``
curve difference.
"""

import sys

import numpy as np

from pnm_petsc.post.front import front_growth, front_limited
from pnm_petsc.post.reader import RunFile
from pnm_petsc.verify.check_steprule import curve_difference
from pnm_petsc.verify.measures import jaccard


def read(path):
    """What the table needs from one run file (a complete or a checkpointed run)."""
    with RunFile(path) as run:
        s, cfg, ts = dict(run.summary), dict(run.config), run.timeseries
        n = cfg["Nx"] * cfg["Ny"]
        invaded = np.asarray(ts["n_invaded"], dtype=float)
        T_p = s.get("T_p", float("nan"))
        t_inv = np.asarray(run.t_invaded)
        mask = t_inv <= T_p * (1 + 1e-12) if np.isfinite(T_p) else None
        return dict(path=path, status=run.status, cfg=cfg, s=s, n=n, invaded=invaded,
                    series=dict(PV=np.asarray(ts["PV"]), P_inj=np.asarray(ts["P_inj"])),
                    mask=mask)


def front_steps(r):
    """Steps that filled fewer than ``0.8 fill_batch`` pores, the pores they invaded, and
    ``beta`` of ``dI = a I^beta`` fitted on the later half of them
    (:func:`pnm_petsc.post.front.front_growth`)."""
    mask, _, dI = front_limited(r["invaded"], r["cfg"]["fill_batch"])
    fit = front_growth(r["invaded"], r["cfg"]["fill_batch"])
    return int(mask.sum()), float(dI[mask].sum()), fit[1] if fit else float("nan")


def table(runs, ref=None):
    """Markdown rows for the runs, compared with ``ref`` where given."""
    head = ["run", "status", "ranks", "fill_batch", "steps", "front-limited steps (pores)",
            "beta", "wall (h)", "peak MB/rank", "S_p", "P_p (Pa)", "P_avg (Pa)"]
    if ref is not None:
        head += ["overlap", "|dS_p|", "|dP_avg|/P_avg", "P_inj(PV) mean rel. diff."]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in runs:
        s = r["s"]
        k, pores, beta = front_steps(r)
        row = [r["cfg"].get("name", r["path"]), r["status"], s.get("ranks"),
               r["cfg"]["fill_batch"], s.get("steps"), f"{k} ({pores / r['n']:.1%} of N)",
               f"{beta:.2f}", f"{s.get('wall_s', float('nan')) / 3600:.2f}",
               f"{s.get('rss_max_mb', float('nan')):.0f}", f"{s.get('S_p', float('nan')):.4f}",
               f"{s.get('P_p', float('nan')):.1f}", f"{s.get('P_avg', float('nan')):.1f}"]
        if ref is not None:
            if r is ref:
                row += ["1", "0", "0", "0"]
            elif r["mask"] is not None and ref["mask"] is not None:
                l1, _ = curve_difference(r["series"], ref["series"])
                row += [f"{jaccard(r['mask'], ref['mask']):.3f}",
                        f"{abs(s['S_p'] - ref['s']['S_p']):.2e}",
                        f"{abs(s['P_avg'] / ref['s']['P_avg'] - 1):.2e}", f"{l1:.2e}"]
            else:
                row += ["n/a (not percolated)"] * 4
        out.append("| " + " | ".join(map(str, row)) + " |")
    return out


def main(argv):
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    runs = [read(p) for p in argv]
    print("\n".join(table(runs, runs[1] if len(runs) > 1 else None)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
