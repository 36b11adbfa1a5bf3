"""The table of issue #16 item 3 (and issue #29 item 6, the plain command) from the run
files of ``run.sh``: ``python runs/soft-solids/summary.py runs/soft-solids/out``. A run that
stopped shows the first line of its message (what stopped and the option to try) and the
diagnosis of the evidence after it."""

import glob
import os
import re
import sys

import h5py
import numpy as np


def row(path):
    with h5py.File(path, "r") as f:
        s, ts, cfg = f["summary"].attrs, f["timeseries"], f["config"].attrs
        its = ts["coupling_its"][...]
        return dict(
            law=cfg["contact"], E=float(cfg["E_star"]), status=str(s.get("status", "?")),
            steps=int(s.get("steps", len(its))), percolated=bool(s.get("percolated", False)),
            wall=float(s.get("wall_s", np.nan)),
            its=float(its.mean()) if its.size else np.nan, its_max=int(its.max(initial=0)),
            snes=float(ts["snes_its"][...].mean()) if its.size else np.nan,
            maxed=int(s.get("couple_maxed", -1)),
            S_p=float(s.get("S_p", np.nan)), u_max=float(s.get("u_max", np.nan)),
            n_open=int(s.get("n_open_max", -1)), error=str(s.get("error", "")),
            newton=int(s.get("couple_newton", -1)), snapped=int(s.get("couple_snapped", 0)))


#: The diagnoses a stop can end with (README model note 13), most specific first.
DIAGNOSES = (
    (r"equilibria connected to the step's start end at ([0-9.e+-]+)",
     "the equilibrium path from the last step ends at lam = {0}"),
    (r"no meniscus set was\s+found", "no meniscus set found in equilibrium with its displacement"),
    (r"solid's Newton did not reach", "the solid's Newton failed"),
    (r"solid found no equilibrium", "the (Mindlin) solid found no equilibrium"),
    (r"coupling loop cannot converge", "the loop cannot converge"),
)


def outcome(r):
    """``percolated``, or where the run stopped and its diagnosis, in a few words."""
    if r["percolated"]:
        return "percolated"
    err = r["error"] or r["status"]
    where = re.search(r"step (\d+)", err)
    first = err.split("\n")[0]
    if "\n" in err:  # since issue #29 the first line says what to try
        return f"stopped: {first[:200]}"
    for pattern, text in DIAGNOSES:
        m = re.search(pattern, err)
        if m:
            found = f"stop at step {where.group(1) if where else '?'}: {text.format(*m.groups())}"
            return found + evidence(err) + relaxation(err)
    return err[:150]


def evidence(err):
    """What the stop's message concludes at the end of the path (model note 13)."""
    if "a meniscus starts or stops moving right there" in err:
        return " (a meniscus switch)"
    if re.search(r"folds there \([^)]*\)\s*$", err):
        return " (a fold)"
    if "folds there" in err:
        return " (fold or switch)"
    return ""


def relaxation(err):
    """How far the relaxation past the path's end got (model note 15), in a few words."""
    m = re.search(r"get \|F\| down to ([0-9.e+-]+) F\(h0\) at best.*?moved up to ([0-9.e+-]+) "
                  r"h0", err)
    if not m:
        return ""
    text = f"; relaxed: force residual >= {m.group(1)} F(h0), moved {m.group(2)} h0"
    if "no contact holds it on that axis" in err.split("overdamped relaxation")[-1]:
        text += ", a particle no contact holds"
    return text


def main(out):
    rows = sorted((row(p) for p in glob.glob(os.path.join(out, "*.h5"))),
                  key=lambda r: (r["law"] != "normal", -r["E"]))
    print("| contact | E* (kPa) | outcome | steps | wall (s) | coupling its/step (max) | "
          "mechanics Newton its/step | steps by coupled Newton | of those, snaps (note 15) | "
          "steps at couple_max_it | S_p | u_max (um) | open contacts (max) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        # the whole text of a stop is in the log and the run file's /summary error
        print(f"| {r['law']} | {r['E'] / 1e3:g} | {outcome(r)} | {r['steps']} | {r['wall']:.0f} | "
              f"{r['its']:.2f} ({r['its_max']}) | {r['snes']:.2f} | {r['newton']} | "
              f"{r['snapped']} | {r['maxed']} | "
              f"{r['S_p']:.4f} | {r['u_max'] * 1e6:.1f} | {r['n_open']} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "runs/soft-solids/out")
