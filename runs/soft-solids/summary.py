"""The table of issue #16 item 3 from the run files of ``run.sh``:
``python runs/soft-solids/summary.py runs/soft-solids/out``."""

import glob
import os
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
            snes=float(ts["snes_its"][...].mean()) if its.size else np.nan, maxed=int(s.get("couple_maxed", -1)),
            S_p=float(s.get("S_p", np.nan)), u_max=float(s.get("u_max", np.nan)),
            n_open=int(s.get("n_open_max", -1)), error=str(s.get("error", "")))


def main(out):
    rows = sorted((row(p) for p in glob.glob(os.path.join(out, "*.h5"))),
                  key=lambda r: (r["law"] != "normal", -r["E"]))
    print("| contact | E* (kPa) | outcome | steps | wall (s) | coupling its/step (max) | "
          "mechanics Newton its/step | steps at couple_max_it | S_p | u_max (um) | open contacts (max) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        # the stop's first clause: where and which diagnosis (the whole text is in the log)
        outcome = "percolated" if r["percolated"] else (r["error"] or r["status"])[:150]
        print(f"| {r['law']} | {r['E'] / 1e3:g} | {outcome} | {r['steps']} | {r['wall']:.0f} | "
              f"{r['its']:.2f} ({r['its_max']}) | {r['snes']:.2f} | {r['maxed']} | "
              f"{r['S_p']:.4f} | {r['u_max'] * 1e6:.1f} | {r['n_open']} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "runs/soft-solids/out")
