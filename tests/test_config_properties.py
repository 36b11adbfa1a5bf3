"""Property-based checks of the configuration: every invalid value names its field."""

import math

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from pnm_petsc.model.config import FIELDS, Config, ConfigError  # noqa: E402

POSITIVE = ("a", "mu_def", "q", "E_star", "dt_max", "k_stab", "couple_rtol", "haines_drop")
NON_NEGATIVE = ("mu_in", "sigma", "snapshot_pv", "checkpoint_every_s")
not_finite = st.sampled_from([math.nan, math.inf, -math.inf])


@pytest.mark.unit
@settings(max_examples=60, deadline=None)
@given(field=st.sampled_from(POSITIVE + NON_NEGATIVE), value=not_finite)
def test_non_finite_numbers_are_refused_by_name(field, value):
    with pytest.raises(ConfigError) as err:
        Config.from_dict({field: value})
    assert err.value.field == field and field in str(err.value)


@pytest.mark.unit
@settings(max_examples=60, deadline=None)
@given(field=st.sampled_from(POSITIVE), value=st.floats(max_value=0.0, allow_nan=False))
def test_non_positive_values_are_refused(field, value):
    with pytest.raises(ConfigError) as err:
        Config.from_dict({field: value})
    assert field in str(err.value)


@pytest.mark.unit
@settings(max_examples=60, deadline=None)
@given(n=st.integers(min_value=-10**6, max_value=10**6))
def test_network_size_rule(n):
    ok = 4 <= n <= 100_000 and n % 2 == 0
    if ok:
        assert Config.from_dict({"Nx": n, "Ny": 4}).Nx == n
    else:
        with pytest.raises(ConfigError, match="Nx"):
            Config.from_dict({"Nx": n, "Ny": 4})


@pytest.mark.unit
@settings(max_examples=80, deadline=None)
@given(lam=st.floats(allow_nan=True, allow_infinity=True, width=64))
def test_disorder_range(lam):
    ok = math.isfinite(lam) and 0 <= lam < 1 and (1 + lam) * 0.5e-3 < 1e-3
    if ok:
        assert Config.from_dict({"lam": lam}).lam == lam
    else:
        with pytest.raises(ConfigError, match="lam"):
            Config.from_dict({"lam": lam})


@pytest.mark.unit
@settings(max_examples=60, deadline=None)
@given(field=st.sampled_from(["mechanics", "trapping"]),
       value=st.one_of(st.integers(), st.floats(allow_nan=False), st.text(max_size=5)))
def test_booleans_must_be_booleans(field, value):
    with pytest.raises(ConfigError, match=field):
        Config.from_dict({field: value})


@pytest.mark.unit
@settings(max_examples=60, deadline=None)
@given(key=st.text(min_size=1, max_size=12).filter(lambda k: k not in FIELDS))
def test_unknown_keys_are_errors(key):
    with pytest.raises(ConfigError, match="unknown key"):
        Config.from_dict({key: 1})


@pytest.mark.unit
@settings(max_examples=40, deadline=None)
@given(E=st.floats(min_value=1e3, max_value=1e12), nu=st.floats(min_value=-0.99,
                                                                 max_value=0.49))
def test_E_and_nu_resolve_to_E_star(E, nu):
    cfg = Config.from_dict({"E": E, "nu": nu})
    assert cfg.E_star == pytest.approx(E / (2 * (1 - nu * nu)), rel=1e-12)
