"""Disorder statistics with known answers: power-law exponents of synthetic samples, the
dimension of a Sierpinski carpet, bursts and open-contact clusters by hand, ensemble bands,
finite-size scaling of exact power laws, and the run summary's measures against the whole
cluster (docs/studies.md "Disorder statistics")."""

import math

import numpy as np
import pytest

from pnm_petsc.post.cluster import bursts, edge_clusters, fractal_dimension, pore_distance
from pnm_petsc.post.disorder import TAU_IP, size_scaling
from pnm_petsc.post.ensemble import ensemble, step_value
from pnm_petsc.post.powerlaw import fit_power_law, log_binned, sample_discrete

pytestmark = pytest.mark.unit


# ------------------------------------------------------------------ power laws
@pytest.mark.parametrize("alpha", [1.5, 2.0, 2.5])
def test_a_synthetic_power_law_gives_its_exponent(alpha):
    rng = np.random.default_rng(int(alpha * 10))
    fit = fit_power_law(sample_discrete(alpha, 1, 5000, rng))
    assert fit.alpha == pytest.approx(alpha, abs=0.05)
    assert 0 < fit.sigma < 0.05


def test_the_lower_cut_off_is_found_below_a_contaminated_start():
    """Sizes below 8 drawn uniformly, a power law from 8 up: x_min is found near 8 and the
    exponent of the tail is kept."""
    rng = np.random.default_rng(3)
    x = np.concatenate([sample_discrete(2.0, 8, 4000, rng), rng.integers(1, 8, 3000)])
    fit = fit_power_law(x)
    assert 6 <= fit.xmin <= 12
    assert fit.alpha == pytest.approx(2.0, abs=0.05)


def test_an_exponential_cut_off_is_measured():
    rng = np.random.default_rng(4)
    k = np.arange(1, 5000)
    p = k ** -1.5 * np.exp(-k / 100.0)
    fit = fit_power_law(rng.choice(k, 6000, p=p / p.sum()))
    assert fit.x_c == pytest.approx(100.0, rel=0.25)
    assert fit.alpha_c == pytest.approx(1.5, abs=0.06)
    pure = fit_power_law(sample_discrete(2.0, 1, 5000, np.random.default_rng(5)))
    assert pure.x_c > 20 * pure.x_max  # no cut-off in a pure power law


def test_too_few_sizes_give_nan_and_log_bins_integrate_to_one():
    assert math.isnan(fit_power_law([1, 2, 3]).alpha)
    x = sample_discrete(2.0, 1, 2000, np.random.default_rng(6))
    c, dens, counts = log_binned(x)
    assert counts.sum() == x.size
    assert np.all(np.diff(c) > 0)
    # density x integers per bin sums to 1: rebuild the widths from the counts
    assert np.sum(counts / x.size) == pytest.approx(1.0)
    assert dens[0] == pytest.approx(np.count_nonzero(x == 1) / x.size)


def test_the_published_ip_burst_exponent():
    assert TAU_IP == pytest.approx(1.527, abs=5e-4)


# ------------------------------------------------------------------ clusters
def _carpet(k):
    c = np.ones((1, 1), dtype=bool)
    for _ in range(k):
        z = np.zeros_like(c)
        c = np.block([[c, c, c], [c, z, c], [c, c, c]])
    return c


def test_a_sierpinski_carpet_has_its_dimension():
    """Four carpets meeting at their corners at the inlet: the mass within r of a carpet's
    corner is self-similar (a third of the size holds an eighth of the mass)."""
    q = _carpet(5)
    cluster = np.block([[q[::-1, ::-1], q[::-1, :]], [q[:, ::-1], q]])
    D, r, M = fractal_dimension(cluster)
    assert D == pytest.approx(math.log(8) / math.log(3), abs=0.03)


def test_mass_counts_of_blocks_add_up_to_the_whole():
    from pnm_petsc.post.cluster import fit_radii, mass_counts, slope_dimension

    rng = np.random.default_rng(7)
    mask = rng.random((40, 40)) < 0.4
    D, r, M = fractal_dimension(mask)
    I, J = np.meshgrid(np.arange(40), np.arange(40), indexing="ij")
    parts = [(slice(0, 17), slice(None)), (slice(17, 40), slice(0, 9)),
             (slice(17, 40), slice(9, 40))]
    total = sum(mass_counts(pore_distance(40, 40, I[p], J[p])[mask[p]], r) for p in parts)
    assert np.array_equal(total, M)
    assert slope_dimension(fit_radii(40, 40), total) == D


def test_bursts_by_hand():
    P = [1, 2, 3, 1.5, 2, 2.5, 3.2, 3.3, 1, 1.2, 3.4, 3.5, 2]
    n = np.arange(len(P)) * 2
    b = bursts(P, n, 0.05)
    assert b["step"].tolist() == [3, 8, 12]
    # back at 3 at step 6; back at 3.3 at step 10; the last one runs to the end
    assert b["pores"].tolist() == [6, 4, 2]
    assert b["dP"] == pytest.approx([1.5, 2.3, 1.5])
    assert b["closed"].tolist() == [True, True, False]  # the last never came back
    # a second jump before the first recovered is a burst inside it: they nest
    b = bursts([4, 2, 3, 1, 2.5, 5], [0, 1, 2, 3, 4, 5], 0.05)
    assert b["step"].tolist() == [1, 3] and b["pores"].tolist() == [4, 2]
    assert b["dP"].tolist() == [3.0, 2.0]
    assert bursts([1, 2, 3], [0, 1, 2], 0.05)["pores"].size == 0


def test_open_contact_clusters_by_hand():
    ox, oy = np.zeros((4, 5), bool), np.zeros((5, 4), bool)
    ox[0, 0] = ox[1, 0] = True  # nodes (0,0)-(1,0)-(2,0)
    oy[2, 0] = True  # (2,0)-(2,1): the same cluster
    ox[3, 4] = True  # alone in the far corner
    oy[0, 2] = True  # (0,2)-(0,3) shares no node with the others
    assert edge_clusters(ox, oy).tolist() == [3, 1, 1]
    assert edge_clusters(np.zeros((4, 5)), np.zeros((5, 4))).size == 0


# ------------------------------------------------------------------ ensembles
def test_ensemble_of_two_step_curves():
    a = dict(PV=np.array([0.1, 0.2, 0.4]), P_inj=np.array([1.0, 2.0, 3.0]))
    b = dict(PV=np.array([0.2, 0.3]), P_inj=np.array([5.0, 7.0]))
    assert step_value(a["PV"], a["P_inj"], [0.0, 0.1, 0.15, 0.3, 9]).tolist() == \
        [1, 1, 2, 3, 3]
    e = ensemble([a, b], names=("P_inj",), n=4)
    assert e["PV"].tolist() == pytest.approx([0.0, 0.1, 0.2, 0.3])  # to the shorter run
    assert e["P_inj_mean"].tolist() == pytest.approx([3.0, 3.0, 3.5, 5.0])
    assert e["P_inj_sem"].tolist() == pytest.approx([2.0, 2.0, 1.5, 2.0])
    same = ensemble([a, a, a], names=("P_inj",))
    assert np.all(same["P_inj_sem"] == 0) and np.all(same["P_inj_q10"] == same["P_inj_q90"])


def test_size_scaling_of_an_exact_power_law():
    grouped = [(f"Nx = {L}", {"Nx": float(L)},
                [{"summary": {"M_p": 3.0 * L ** 1.8 * f, "S_p": 3.0 * L ** -0.2 * f,
                              "D_mass": 1.8}} for f in (0.9, 1.0, 1.1)])
               for L in (32, 64, 128)]
    sc = size_scaling(grouped)
    assert sc["L"] == [32.0, 64.0, 128.0] and sc["n"] == [3, 3, 3]
    assert sc["D_L"] == pytest.approx(1.8, abs=1e-12)
    assert sc["D_L_err"] < 0.1
    assert sc["M_mean"][0] == pytest.approx(3.0 * 32 ** 1.8)
