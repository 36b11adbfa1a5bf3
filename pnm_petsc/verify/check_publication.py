"""Check 4: the publication's observations (MODEL.md section 11 items 1-6) on case A.

Coupled runs on the ``N x N`` network (case A unless varied): coupled and uncoupled past
percolation (item 1), stiffness (2), invading viscosity (3), rate (4), a disorder
ensemble with ``fill_batch`` > 1 (5); item 6 uses every coupled run. The items are judged
in :mod:`.publication_items`.
"""

from ..model.config import DT_MAX_UNCAPPED
from . import publication_items as items
from .measures import boundary_fraction, ip_overlap
from .report import CheckResult
from .runs import Task
from .sizes import estimate_s

NAME, TITLE = "publication", "The publication's observations (MODEL.md section 11)"
ANDERSON = 10  # couple_anderson of the runs on a solid softer than case A
SERIES = ("t", "PV", "P_inj", "S", "u_max", "n_open", "volume_error", "V")


def _keep(res, ip=False):
    """Keep the invaded mask at percolation, its boundary fraction and (``ip``) its overlap
    with the invasion-percolation cluster of the initial radii; drop the other fields."""
    f = res.pop("fields") or {}
    perc = res.pop("perc_fields", None) or f
    out = {}
    if "invaded" in perc:
        out.update(mask=perc["invaded"], boundary=boundary_fraction(perc["invaded"]))
        if ip:
            out["ip_overlap"] = ip_overlap(perc["invaded"], f["r0"], trapping=True)
    return out


def _task(key, sz, cost_frac, fb=1, fields=("invaded",), ip=False, **cfg):
    N = sz["N"]
    spec = dict(case="A", Nx=N, Ny=N, snapshot_pv=0.0, fill_batch=fb, **cfg)
    if fb > 1:
        spec["dt_max"] = DT_MAX_UNCAPPED
    mech = spec.get("mechanics", True)
    return Task(key, cfg=spec, fields=fields, post=_keep, args=dict(ip=ip), series=SERIES,
                cost=estimate_s(N, cost_frac, mechanics=mech, fill_batch=fb))


def plan(sz):
    """The runs of this check."""
    tasks = [_task("A-past", sz, 1.0, stop=sz["stop_past"], ip=True,
                   fields=("invaded", "r0")),
             _task("uncoupled-past", sz, 1.0, stop=sz["stop_past"], mechanics=False)]
    # A solid softer than case A's slows the plain coupling loop to 20 - 100 iterations a
    # step (E* = 50 kPa on 80 x 80); Anderson mixing reaches the same fixed point in ~14.
    tasks += [_task(f"E{v:g}", sz, 0.7 if v >= 500e3 else 2.5, E_star=v,
                    couple_anderson=ANDERSON if v < 500e3 else 0) for v in sz["stiffness"]]
    tasks += [_task(f"mu{v:g}", sz, 0.2 if v < 1e-3 else 0.5, mu_in=v)
              for v in sz["viscosity"]]
    tasks += [_task(f"q{v:g}", sz, 0.4, q=v, ip=True, fields=("invaded", "r0"))
              for v in sz["rates"]]
    for lam in sz["lams"]:
        for k in range(sz["lam_realizations"]):
            tasks.append(_task(f"lam{lam:g}-{k}", sz, 0.6, fb=sz["lam_fb"], lam=lam,
                               seed=5000 + k))
    return tasks


def evaluate(results, sz, figdir):
    """The six items."""
    N = sz["N"]
    chk = CheckResult(NAME, TITLE, setup=(
        f"Case A (E* = 500 kPa, mu_in = 28 mPa s, q = 1e-6 m3/s, sigma = 45 mN/m, lam = 0.3) "
        f"on {N} x {N}, mechanics on, fill_batch = 1, seed 0, one run per parameter value: "
        f"E* in {{{', '.join(f'{v:g}' for v in sz['stiffness'])}}} Pa (below 500 kPa with "
        f"couple_anderson = {ANDERSON}: the same fixed point, reached faster), mu_in in "
        f"{{{', '.join(f'{v:g}' for v in sz['viscosity'])}}} Pa s, q in "
        f"{{{', '.join(f'{v:g}' for v in sz['rates'])}}} m3/s (each besides case A); coupled "
        f"and uncoupled runs go on to {sz['stop_past']}; disorder: lam in "
        f"{{{', '.join(f'{v:g}' for v in sz['lams'])}}} x {sz['lam_realizations']} "
        f"realizations with **fill_batch = {sz['lam_fb']}**. Quantities 'at percolation' "
        f"(S_p, P_avg, P_std, u_max) are taken over the steps up to percolation."))
    runs = {k: items.until_percolation(v) for k, v in results.items()
            if v.get("status") == "complete"}
    failed = sorted(k for k, v in results.items() if v.get("status") != "complete")
    if failed:
        chk.add("runs", "every run completes", "not complete: " + ", ".join(
            f"{k} ({results[k].get('status')}: {results[k].get('error', '')[:80]})"
            for k in failed), False)
    chk.numbers["runs"] = {k: dict(r["p"], boundary=r.get("boundary"),
                                   ip_overlap=r.get("ip_overlap"), steps=r.get("steps"),
                                   wall_s=r.get("wall_s")) for k, r in runs.items()}
    for fn in (items.coupling, items.stiffness, items.viscosity, items.rate, items.disorder,
               items.forces):
        try:
            fn(chk, runs, sz, figdir)
        except (KeyError, ValueError, IndexError) as exc:
            chk.add(fn.__name__, "evaluated", f"missing runs or values: {exc!r}", False)
    return chk
