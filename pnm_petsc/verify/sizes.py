"""Network sizes, realizations and fill_batch of every check: the full run and ``--quick``.

Budget of the full run (2 cores, per-step costs measured at 32-64 pores a side and
extrapolated linearly in the pore count; case A 80 x 80 coupled: 38 ms a step, 1 rank):
about 50 minutes, see ``ESTIMATE_MIN``. ``--quick`` keeps the machinery and shrinks
everything to 24 - 48 pores a side and 1 - 3 realizations (under a minute on 2 ranks).
"""

#: Sizes of the full run.
FULL = {
    "ip": dict(N=128, realizations=3, q=1e-15, rtol="1e-12", q_finite=1e-13, ref_N=512,
               ref_realizations=6,
               ref_trap_N=256, ref_trap_realizations=6),
    "fingering": dict(N=256, realizations=4, q=1e-4, fb_vf=4, fb_compact=128,
                      probe_N=64, probe_realizations=4),
    "regimes": dict(N=64, q=[1e-11, 1e-9, 1e-7, 1e-5, 1e-3], mo=[1e-4, 1e-2, 1.0, 1e2]),
    "publication": dict(N=80, stop_past="pv:2", stiffness=[50e3, 50e6],
                        viscosity=[0.0, 1e-5, 1e-4, 1e-3], rates=[1e-10, 1e-9, 1e-8, 1e-7],
                        lams=[0.1, 0.5, 0.9], lam_realizations=20, lam_fb=8),
    "lab": dict(N=80),
    "conservation": dict(N_ranks=48, N_fb=128, fbs=[1, 2, 4, 8, 16, 32, 64]),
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
                        lams=[0.1, 0.5, 0.9], lam_realizations=3, lam_fb=8),
    "lab": dict(N=32),
    "conservation": dict(N_ranks=32, N_fb=48, fbs=[1, 2, 4, 8, 16]),
}

#: Estimated wall minutes of the full run per check on 2 ranks with today's step costs
#: (coupled 6e-6 N^2 s a step, uncoupled 2.2e-6 N^2 s; 1-rank tasks on both ranks):
#: ip 6 runs x ~60 s + references; fingering 4 x ~260 s (VF) + 4 x ~90 s (compact);
#: regimes 20 x ~11 s; publication 13 runs of 40-260 s + 60 x ~24 s; lab 2 x ~220 s in
#: parallel; conservation fill_batch = 1 on 128 x 128 alone ~370 s.
ESTIMATE_MIN = {"ip": 3.5, "fingering": 12, "regimes": 2, "publication": 22, "lab": 4,
                "conservation": 7}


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
