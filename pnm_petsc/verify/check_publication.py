"""Check 4: the publication's observations (MODEL.md section 11 items 1-6) on case A.

Coupled runs on the ``N x N`` network (case A unless varied): coupled and uncoupled past
percolation (item 1), stiffness (2), invading viscosity (3), rate (4), a disorder
ensemble with ``fill_batch`` > 1 (5); item 6 uses every coupled run. The items are judged
in :mod:`.publication_items`. The whole set runs once per contact law of
``sz["contacts"]`` (MODEL.md section 6: ``normal``, ``mindlin``), judged per law and
compared side by side, with the displacement maps of case A under each law.
"""

import os

import numpy as np

from ..model.config import DT_MAX_UNCAPPED
from ..post.anisotropy import axis_diagonal_ratio
from . import figures as F
from . import publication_items as items
from .measures import boundary_fraction, ip_overlap
from .report import CheckResult, fmt, md_table
from .runs import Task
from .sizes import estimate_s

NAME, TITLE = "publication", "The publication's observations (MODEL.md section 11)"
ANDERSON = 10  # couple_anderson of the runs on a solid softer than case A
SERIES = ("t", "PV", "P_inj", "S", "u_max", "n_open", "volume_error", "V")


def _ring(N):
    """Ring of the axis/diagonal ratio: 10 - 30 pores from the inlet on 80 x 80 (issue #16),
    the same fractions of smaller networks."""
    return N / 8.0, 3.0 * N / 8.0


def _keep(res, ip=False):
    """Keep the invaded mask at percolation, its boundary fraction and (``ip``) its overlap
    with the invasion-percolation cluster of the initial radii; of the displacement at
    percolation (if gathered) the axis/diagonal ratio and the map; drop the other fields."""
    f = res.pop("fields") or {}
    perc = res.pop("perc_fields", None) or f
    out = {}
    if "invaded" in perc:
        out.update(mask=perc["invaded"], boundary=boundary_fraction(perc["invaded"]))
        if ip:
            out["ip_overlap"] = ip_overlap(perc["invaded"], f["r0"], trapping=True)
    if perc.get("u") is not None:
        u = np.asarray(perc["u"])  # (2, Nx + 1, Ny + 1)
        N = u.shape[1] - 1
        out.update(u=u.astype(np.float32), u_max_perc=float(np.hypot(u[0], u[1]).max()),
                   axis_ratio=axis_diagonal_ratio(u, (N / 2, N / 2), *_ring(N)))
    return out


def _make_task(key, sz, cost_frac, fb=1, fields=("invaded",), ip=False, contact="normal",
               **cfg):
    N = sz["N"]
    spec = dict(case="A", Nx=N, Ny=N, snapshot_pv=0.0, fill_batch=fb, **cfg)
    if contact != "normal":
        spec["contact"] = contact
    if fb > 1:
        spec["dt_max"] = DT_MAX_UNCAPPED
    mech = spec.get("mechanics", True)
    # a Mindlin step costs about twice an axial one (8-entry Jacobian, GMRES)
    cost = estimate_s(N, cost_frac, mechanics=mech, fill_batch=fb)
    return Task(f"{contact}/{key}", cfg=spec, fields=fields, post=_keep, args=dict(ip=ip),
                series=SERIES, cost=cost * (2.0 if mech and contact == "mindlin" else 1.0))


#: Runs without a solid, the same under every contact law: run once, shared.
SHARED = ("uncoupled-past",)


def plan(sz):
    """The runs of this check: the same set for every contact law (keys ``law/run``)."""
    tasks = []
    for k, contact in enumerate(sz.get("contacts", ("normal",))):
        tasks += _plan(sz, contact, shared=k == 0)
    return tasks


def _plan(sz, contact, shared=True):
    def _task(key, sz, cost_frac, **kw):
        return _make_task(key, sz, cost_frac, contact=contact, **kw)

    tasks = [_task("A-past", sz, 1.0, stop=sz["stop_past"], ip=True,
                   fields=("invaded", "r0", "u"))]
    if shared:
        tasks.append(_task("uncoupled-past", sz, 1.0, stop=sz["stop_past"], mechanics=False))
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
    """The six items for every contact law, side by side."""
    laws = list(sz.get("contacts", ("normal",)))
    if len(laws) == 1:
        return _evaluate_law(_of_law(results, laws[0]), sz, figdir, laws[0])
    chk = CheckResult(NAME, TITLE)
    per_law = {}
    for law in laws:
        sub = _evaluate_law(_of_law(results, law), sz, figdir, law)
        per_law[law] = sub
        if not chk.setup:
            chk.setup = sub.setup + (" The whole set runs once per contact law ("
                                     + ", ".join(f"contact = {v!r}" for v in laws)
                                     + ", MODEL.md section 6); criteria are judged per law.")
        for c in sub.criteria:
            chk.add(f"[{law}] {c.label}", c.criterion, c.measured, c.passed)
        chk.text += [f"**contact = {law!r}.** {t}" for t in sub.text]
        chk.figures += [(p, f"contact = {law!r}: {cap}") for p, cap in sub.figures]
        chk.numbers[law] = sub.numbers
        if sub.error:
            chk.error = f"{law}: {sub.error}"
    chk.text.insert(0, _side_by_side(per_law, laws))
    _contact_figure(chk, laws, results, sz, figdir)
    return chk


def _of_law(results, law):
    """The results of one contact law, keyed without the law's prefix (plus the shared)."""
    out = {k.partition("/")[2]: v for k, v in results.items()
           if k.partition("/")[2] in SHARED}
    out.update({k.partition("/")[2]: v for k, v in results.items()
                if k.partition("/")[0] == law})
    return out


def _status(c):
    return "INFO" if c.passed is None else ("PASS" if c.passed else "**FAIL**")


def _side_by_side(per_law, laws):
    """One row per criterion: its outcome and measured values under each law."""
    labels = []
    for law in laws:
        labels += [c.label for c in per_law[law].criteria if c.label not in labels]
    rows = []
    for label in labels:
        found = {law: next((c for c in per_law[law].criteria if c.label == label), None)
                 for law in laws}
        first = next(c for c in found.values() if c is not None)
        rows.append([label, first.criterion] + [
            "missing" if found[law] is None else f"{_status(found[law])}: "
            f"{found[law].measured}" for law in laws])
    counts = ", ".join(
        f"{law}: {sum(c.passed is True for c in per_law[law].criteria)} pass, "
        f"{sum(c.passed is False for c in per_law[law].criteria)} fail"
        for law in laws)
    return ("Side by side, the same criteria under each contact law (" + counts + "):\n\n"
            + md_table(["item", "criterion", *[f"contact = {law}" for law in laws]], rows))


def _contact_figure(chk, laws, results, sz, figdir):
    """Displacement maps of case A at percolation under each law (issue #16)."""
    runs = [results.get(f"{law}/A-past", {}) for law in laws]
    if not all(r.get("u") is not None for r in runs):
        return
    titles = [f"contact = {law}: axis/diagonal {fmt(r['axis_ratio'])}, u_max "
              f"{fmt(1e6 * r['u_max_perc'])} µm" for law, r in zip(laws, runs, strict=True)]
    N = sz["N"]
    path = F.displacement_row([r["u"] for r in runs], titles, os.path.join(
        figdir, "pub_contact_displacement.png"), a=runs[0].get("a", 1e-3),
        suptitle=f"Case A on {N} x {N} at percolation: |u| (ring of the ratio: "
                 f"{_ring(N)[0]:g}-{_ring(N)[1]:g} pores from the inlet, dashed)",
        ring=_ring(N))
    chk.figures.insert(0, (path, "Displacement of case A at percolation with each contact "
                                 "law (mean |u| near the axes over near the diagonals)"))
    chk.numbers["contact"] = {law: dict(axis_ratio=r["axis_ratio"], u_max=r["u_max_perc"])
                              for law, r in zip(laws, runs, strict=True)}


def _evaluate_law(results, sz, figdir, law):
    """The six items for one contact law."""
    chk = _evaluate(results, sz, figdir)
    tag = f"pub_{law}_"
    root = os.path.dirname(figdir)
    renamed = []
    for p, cap in chk.figures:
        new = os.path.join(os.path.dirname(p), tag + os.path.basename(p)[len("pub_"):])
        os.replace(os.path.join(root, p), os.path.join(root, new))
        renamed.append((new, cap))
    chk.figures = renamed
    a = results.get("A-past", {})
    if a.get("axis_ratio") is not None:
        ok = 0.9 <= a["axis_ratio"] <= 1.1
        chk.add("0 contact: isotropy", f"axis/diagonal ratio of mean |u| {_ring(sz['N'])[0]:g}"
                f"-{_ring(sz['N'])[1]:g} pores from the inlet, case A at percolation (1: "
                "isotropic; judged for mindlin: within [0.9, 1.1])",
                f"{fmt(a['axis_ratio'])}, u_max {fmt(1e6 * a['u_max_perc'])} µm",
                ok if law == "mindlin" else None)
    return chk


def _evaluate(results, sz, figdir):
    """The six items (one contact law's results)."""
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
