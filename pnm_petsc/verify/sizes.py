"""Network sizes, realizations and fill_batch of every check: the full run and ``--quick``.

Budget of the full run (2 cores): about 55 minutes, see ``ESTIMATE_MIN`` (from the
per-task wall times of the previous full run, which took 80 minutes before the stable-
displacement runs' ``dt_max`` was fixed, the soft solid got Anderson mixing, the disorder
ensemble went to ``fill_batch = 16`` and the fill_batch study to 96 x 96). ``--quick``
keeps the machinery and shrinks everything to 24 - 48 pores a side and 1 - 3
realizations (2 - 3 minutes on 2 ranks).
"""

#: Sizes of the full run.
FULL = {
    "ip": dict(N=128, realizations=3, q=1e-15, rtol="1e-12", q_finite=1e-13,
               finite_realizations=1, ref_N=512, ref_realizations=6,
               ref_trap_N=256, ref_trap_realizations=6),
    "fingering": dict(N=256, realizations=4, q=1e-4, fb_vf=4, fb_compact=128,
                      probe_N=64, probe_realizations=4),
    "regimes": dict(N=64, q=[1e-11, 1e-9, 1e-7, 1e-5, 1e-3], mo=[1e-4, 1e-2, 1.0, 1e2]),
    "publication": dict(N=80, stop_past="pv:2", stiffness=[50e3, 50e6],
                        viscosity=[0.0, 1e-5, 1e-4, 1e-3], rates=[1e-10, 1e-9, 1e-8, 1e-7],
                        lams=[0.1, 0.5, 0.9], lam_realizations=20, lam_fb=16,
                        contacts=["normal", "mindlin"]),
    "lab": dict(N=80),
    "conservation": dict(N_ranks=48, N_fb=96, fbs=[1, 2, 4, 8, 16, 32, 64], tols=[0.5, 1, 2, 4]),
    "steprule": dict(N=128, seed=0, tols=[0.5, 2.0]),
    "faster": dict(N=128, N_soft=64, seeds=[0, 1, 2]),
}

#: Reduced sizes: the machinery end to end in a few minutes (not a verification).
QUICK = {
    "ip": dict(N=48, realizations=2, q=1e-15, rtol="1e-12", q_finite=1e-13, ref_N=512,
               ref_realizations=6,
               ref_trap_N=128, ref_trap_realizations=2),
    "fingering": dict(N=48, realizations=2, q=1e-4, fb_vf=4, fb_compact=16,
                      probe_N=32, probe_realizations=2),
    "regimes": dict(N=32, q=[1e-11, 1e-7, 1e-3], mo=[1e-4, 1.0, 1e2]),
    "publication": dict(N=32, stop_past="pv:1.5", stiffness=[50e3, 50e6],
                        viscosity=[0.0, 1e-4], rates=[1e-9, 1e-8, 1e-7],
                        lams=[0.1, 0.5, 0.9], lam_realizations=3, lam_fb=8,
                        contacts=["normal", "mindlin"]),
    "lab": dict(N=32),
    "conservation": dict(N_ranks=32, N_fb=48, fbs=[1, 2, 4, 8, 16], tols=[2]),
    "steprule": dict(N=32, seed=0, tols=[2.0]),
    "faster": dict(N=32, N_soft=24, seeds=[0]),
}

#: Estimated wall minutes of the full run per check on 2 ranks (1-rank tasks on both ranks;
#: checks of a group share a farm, see ``__main__.GROUPS``), from the per-task times of the
#: December 2026 runs: ip 6 runs at q = 1e-15 of 30-85 s + 2 at 1e-13 + references; regimes
#: 20 x ~8 s; lab oil ~290 s, water ~50 s; fingering 4 VF x ~600 s (fill_batch 4) + 4
#: compact x ~210 s (fill_batch 128); publication 13 runs of 25-180 s, E* = 50 kPa ~530 s
#: (Anderson), 60 x ~11 s (fill_batch 16), once per contact law (issue #16: a Mindlin run
#: costs about twice an axial one, estimated); conservation fill_batch = 1 on 96 x 96
#: ~120 s.
ESTIMATE_MIN = {"ip": 4.5, "fingering": 27, "regimes": 1.5, "publication": 45, "lab": 3,
                "conservation": 3, "steprule": 52, "faster": 60}


def sizes(quick):
    """The size table for ``--quick`` (True) or the full run (False)."""
    return QUICK if quick else FULL


def estimate_s(N, invaded_fraction, mechanics=False, fill_batch=1):
    """Rough wall seconds of a run on one rank (to start the longest tasks first).

    About ``invaded_fraction N^2 / fill_batch`` steps of ``2.2e-6 N^2`` s (mechanics off)
    or ``6e-6 N^2`` s (coupled), as measured on 32-80 pores a side.
    """
    per_step = (6e-6 if mechanics else 2.2e-6) * N * N
    return per_step * invaded_fraction * N * N / fill_batch
