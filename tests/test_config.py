"""Tests for pnm_petsc.model.config: defaults, validation messages, case files, overrides."""

import ast
import math
import pickle
import re
from pathlib import Path

import pytest

from pnm_petsc.model.config import (
    FIELDS,
    Config,
    ConfigError,
    describe_fields,
    load_case,
    parse_override,
    resolve,
)

ROOT = Path(__file__).resolve().parents[1]
CASES = sorted((ROOT / "runs" / "cases").glob("*.toml"))


@pytest.mark.unit
def test_defaults_resolve_to_model_values():
    c = Config()
    a = 1e-3
    assert (c.Nx, c.Ny, c.a, c.lam, c.seed) == (80, 80, a, 0.3, 0)
    assert c.D == pytest.approx(2 * a)
    assert c.rbar == pytest.approx(a / 2)
    assert c.h0 == pytest.approx(a / 10)
    assert c.E_star == 500e3 and c.E is None and c.nu is None
    vp = 4 * a**2 * (2 * a) * (1 - math.pi / 6)
    assert c.Vp == pytest.approx(vp)
    assert c.Vp == pytest.approx((8 - 4 * math.pi / 3) * a**3)  # MODEL.md: D = 2a form
    assert c.dt_max == pytest.approx(10 * vp / 1e-6)
    assert c.k_stab == pytest.approx(1e-6 * 2 * 500e3 * math.sqrt(a * (a / 10) / 2))
    assert (c.mu_in, c.mu_def, c.q, c.sigma, c.theta) == (28e-3, 1e-3, 1e-6, 45e-3, 0.0)
    assert c.mechanics is True and c.trapping is True
    assert (c.stop, c.stop_kind, c.stop_value) == ("percolation", "percolation", None)
    assert c.n_pores == 6400
    assert Config.from_dict({}) == c


@pytest.mark.unit
def test_derived_defaults_follow_their_inputs():
    c = Config.from_dict({"a": 2e-3, "q": 1e-8, "E_star": 1e6, "h0": 1e-4})
    assert (c.D, c.rbar) == pytest.approx((4e-3, 1e-3))
    assert c.dt_max == pytest.approx(10 * c.Vp / 1e-8)
    assert c.k_stab == pytest.approx(1e-6 * 2 * 1e6 * math.sqrt(2e-3 * 1e-4 / 2))


@pytest.mark.unit
def test_explicit_values_are_kept():
    c = Config.from_dict({"D": 3e-3, "rbar": 0.4e-3, "dt_max": 5.0, "k_stab": 2.0})
    assert (c.D, c.rbar, c.dt_max, c.k_stab) == (3e-3, 0.4e-3, 5.0, 2.0)


@pytest.mark.unit
def test_young_modulus_and_poisson_ratio_give_e_star():
    c = Config.from_dict({"E": 1e6, "nu": 0.3})
    assert c.E_star == pytest.approx(1e6 / (2 * (1 - 0.09)))
    assert (c.E, c.nu) == (1e6, 0.3)
    assert Config.from_dict({"E": 1e6, "nu": 0.0}).E_star == pytest.approx(0.5e6)


@pytest.mark.unit
def test_int_inputs_for_float_fields_become_floats():
    c = Config.from_dict({"E_star": 500000, "theta": 0})
    assert isinstance(c.E_star, float) and isinstance(c.theta, float)


BAD = [
    ({"lam": 1.2}, "lam", "1.2"),
    ({"lam": -0.1}, "lam", "-0.1"),
    ({"lam": 1.0}, "lam", "1.0"),
    ({"Nx": 81}, "Nx", "81"),
    ({"Ny": 33}, "Ny", "33"),
    ({"Nx": 2}, "Nx", "2"),
    ({"Nx": 100002}, "Nx", "100002"),
    ({"Nx": 80.0}, "Nx", "80.0"),
    ({"Nx": True}, "Nx", "true"),
    ({"a": 0}, "a", "0"),
    ({"a": -1e-3}, "a", "-0.001"),
    ({"q": 0}, "q", "0"),
    ({"q": float("nan")}, "q", "nan"),
    ({"q": float("inf")}, "q", "inf"),
    ({"q": "1e-6"}, "q", "'1e-6'"),
    ({"mu_def": 0}, "mu_def", "0"),
    ({"mu_in": -1e-3}, "mu_in", "-0.001"),
    ({"h0": 2e-3}, "h0", "0.002"),
    ({"h0": 5e-3}, "h0", "0.005"),
    ({"h0": 0.0}, "h0", "0.0"),
    ({"rbar": 0.8e-3}, "rbar", "0.0008"),
    ({"rbar": 0.0}, "rbar", "0.0"),
    ({"D": -1.0}, "D", "-1.0"),
    ({"sigma": -1}, "sigma", "-1"),
    ({"theta": 1.6}, "theta", "1.6"),
    ({"theta": -0.1}, "theta", "-0.1"),
    ({"fill_batch": 0}, "fill_batch", "0"),
    ({"fill_batch": 1.5}, "fill_batch", "1.5"),
    ({"seed": -1}, "seed", "-1"),
    ({"seed": 2**63}, "seed", str(2**63)),
    ({"mechanics": 1}, "mechanics", "1"),
    ({"trapping": "yes"}, "trapping", "'yes'"),
    ({"lamda": 0.3}, "lamda", "'lamda'"),
    ({"E_star": 5e5, "E": 1e6, "nu": 0.3}, "E", "1000000.0"),
    ({"E": 1e6}, "nu", "1000000.0"),
    ({"nu": 0.3}, "E", "0.3"),
    ({"E": 1e6, "nu": 0.5}, "nu", "0.5"),
    ({"E": 1e6, "nu": -1.0}, "nu", "-1.0"),
    ({"E": -1.0, "nu": 0.3}, "E", "-1.0"),
    ({"E_star": 0}, "E_star", "0"),
    ({"stop": "foo"}, "stop", "'foo'"),
    ({"stop": "pv:-1"}, "stop", "'pv:-1'"),
    ({"stop": "time:0"}, "stop", "'time:0'"),
    ({"stop": "pv:"}, "stop", "'pv:'"),
    ({"stop": "pv:nan"}, "stop", "'pv:nan'"),
    ({"stop": 2}, "stop", "2"),
    ({"mu_in": 0, "stop": "pv:2"}, "stop", "'pv:2'"),
    ({"couple_rtol": 1.0}, "couple_rtol", "1.0"),
    ({"couple_rtol": 0}, "couple_rtol", "0"),
    ({"couple_max_it": 0}, "couple_max_it", "0"),
    ({"couple_anderson": -1}, "couple_anderson", "-1"),
    ({"couple_anderson": 51}, "couple_anderson", "51"),
    ({"haines_drop": 0}, "haines_drop", "0"),
    ({"haines_drop": 1.5}, "haines_drop", "1.5"),
    ({"dt_max": 0}, "dt_max", "0"),
    ({"k_stab": -1.0}, "k_stab", "-1.0"),
    ({"snapshot_pv": -0.1}, "snapshot_pv", "-0.1"),
    ({"max_steps": -1}, "max_steps", "-1"),
    ({"name": ""}, "name", "''"),
    ({"name": 3}, "name", "3"),
    ({"name": "a/b"}, "name", "'a/b'"),
]


@pytest.mark.unit
@pytest.mark.parametrize("d, field, got", BAD, ids=[f"{f}={g}" for _, f, g in BAD])
def test_invalid_value_names_field_and_value(d, field, got):
    with pytest.raises(ConfigError) as info:
        Config.from_dict(d)
    err = info.value
    assert err.field == field
    assert field in str(err)
    # the value appears as "got X", "name = X" (cross-field rules) or "key X" (unknown keys)
    assert re.search(rf"(got|=|key) {re.escape(got)}(?![\w.])", str(err)), str(err)
    assert str(err) == err.message
    assert isinstance(err, ValueError)


@pytest.mark.unit
def test_messages_state_the_allowed_range():
    cases = {"lam": (1.2, "lam must be in [0, 1), got 1.2"),
             "q": (float("nan"), "q must be a finite number, got nan"),
             "mechanics": (1, "mechanics must be true or false, got 1"),
             "Nx": (81, "Nx must be even (the inlet is the 4 pores at the centre), got 81"),
             "fill_batch": (0, "fill_batch must be an integer >= 1, got 0")}
    for key, (value, message) in cases.items():
        with pytest.raises(ConfigError) as info:
            Config.from_dict({key: value})
        assert str(info.value) == message


@pytest.mark.unit
def test_unknown_key_suggests_close_match_and_lists_keys():
    with pytest.raises(ConfigError) as info:
        Config.from_dict({"lamda": 0.3})
    msg = str(info.value)
    assert msg.startswith("unknown key 'lamda'")
    assert "did you mean 'lam'?" in msg and "known keys: Nx, Ny, a" in msg
    with pytest.raises(ConfigError, match="did you mean 'Nx'"):
        Config.from_dict({"nx": 80})
    with pytest.raises(ConfigError) as info:
        Config.from_dict({"zzzzzz": 1})
    assert "did you mean" not in str(info.value)


@pytest.mark.unit
def test_first_problem_in_field_order_is_reported():
    with pytest.raises(ConfigError) as info:
        Config.from_dict({"name": "", "q": 0, "lam": 2.0, "Nx": 81})
    assert info.value.field == "Nx"
    with pytest.raises(ConfigError) as info:
        Config.from_dict({"name": "", "q": 0, "lam": 2.0})
    assert info.value.field == "lam"


@pytest.mark.unit
def test_inviscid_requires_percolation_stop():
    with pytest.raises(ConfigError) as info:
        Config.from_dict({"mu_in": 0.0, "stop": "time:3"})
    assert info.value.field == "stop" and "outlet would short the inlet" in str(info.value)
    assert Config.from_dict({"mu_in": 0.0}).mu_in == 0.0


@pytest.mark.unit
def test_stop_is_normalized():
    assert Config(stop=" PV: 2 ").stop == "pv:2"
    c = Config(stop="time:3.5")
    assert (c.stop, c.stop_kind, c.stop_value) == ("time:3.5", "time", 3.5)
    assert Config(stop="Percolation").stop == "percolation"
    assert Config(stop="pv:1e-5").stop_value == 1e-5


@pytest.mark.unit
@pytest.mark.parametrize("path", CASES, ids=[p.stem for p in CASES])
def test_every_case_file_loads_and_validates(path):
    first = path.read_text().splitlines()[0]
    assert first.startswith("# ")
    d = load_case(path)
    assert "name" in d
    c = Config.from_dict(d)
    assert (1 + c.lam) * c.rbar < c.a
    assert resolve(str(path), []) == c


@pytest.mark.unit
def test_presets_match_model_table():
    expected = {"A": (500e3, 28e-3, 1e-6, 45e-3), "J": (500e3, 1e-5, 1e-10, 100e-3),
                "R": (50e3, 1e-3, 1e-6, 45e-3), "T": (200e3, 28e-3, 1e-8, 45e-3)}
    for case, values in expected.items():
        c = resolve(str(ROOT / "runs" / "cases" / f"{case}.toml"), [])
        assert (c.E_star, c.mu_in, c.q, c.sigma) == values and c.name == case
    names = {p.stem for p in CASES}
    assert {chr(c) for c in range(ord("A"), ord("T") + 1)} <= names
    assert {"inviscid", "uncoupled", "validation-water", "validation-oil", "small"} <= names
    assert resolve("inviscid", []).mu_in == 0.0  # bare preset name finds runs/cases
    assert resolve("uncoupled", []).mechanics is False
    assert resolve("small", []).n_pores == 400
    w, o = resolve("validation-water", []), resolve("validation-oil", [])
    assert (w.mu_in, w.mu_def, w.sigma, o.mu_in, o.sigma) == (1e-3, 1e-3, 0.0, 28e-3, 45e-3)
    assert (w.a, w.D, w.E_star, w.lam, w.rbar, w.q) == (0.59e-3, 1.59e-3, 50e3, 0.15,
                                                         0.39e-3, 1.67e-7)


@pytest.mark.unit
@pytest.mark.parametrize("text, key, value", [
    ("lam=0.5", "lam", 0.5),
    ("mechanics=false", "mechanics", False),
    ("stop=pv:2", "stop", "pv:2"),
    ('stop="time:3.5"', "stop", "time:3.5"),
    ("Nx=40", "Nx", 40),
    (" q = 1e-8 ", "q", 1e-8),
    ("lam=.5", "lam", 0.5),
    ("name=1e3", "name", "1e3"),
    ("D=none", "D", "none"),
])
def test_parse_override(text, key, value):
    k, v = parse_override(text)
    assert k == key and v == value and type(v) is type(value)


@pytest.mark.unit
def test_parse_override_errors():
    with pytest.raises(ConfigError, match="key=value"):
        parse_override("lam")
    with pytest.raises(ConfigError, match="key=value"):
        parse_override("=3")
    with pytest.raises(ConfigError, match="unknown key 'lamda'"):
        parse_override("lamda=0.3")


@pytest.mark.unit
def test_resolve_order_and_sources(tmp_path):
    case = tmp_path / "c.toml"
    case.write_text('# test\nname = "c"\nlam = 0.1\nE_star = 1e6\n')
    c = resolve(str(case), ["lam=0.5", "lam=0.7", "stop=pv:2", "D=none"])
    assert (c.lam, c.stop, c.E_star, c.name, c.D) == (0.7, "pv:2", 1e6, "c", 2e-3)
    # E and nu from --set supersede the case's E_star instead of clashing with it
    c = resolve(str(case), ["E=1e6", "nu=0.0"])
    assert c.E_star == pytest.approx(0.5e6)
    with pytest.raises(ConfigError, match=r"^--set: lam must be in \[0, 1\), got 1.5"):
        resolve(str(case), ["lam=1.5"])
    case.write_text("lam = 1.5\n")
    with pytest.raises(ConfigError, match="c.toml': lam must be in"):
        resolve(str(case), [])
    assert resolve(None, []) == Config()


@pytest.mark.unit
def test_missing_and_malformed_case_files(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError) as info:
        load_case(missing)
    assert info.value.field is None
    assert str(info.value).startswith(f"case file '{missing}' not found (presets: A, B,")
    bad = tmp_path / "bad.toml"
    bad.write_text("lam = = 0.3\n")
    with pytest.raises(ConfigError) as info:
        load_case(str(bad))
    assert str(bad) in str(info.value) and "not valid TOML" in str(info.value)
    nested = tmp_path / "nested.toml"
    nested.write_text("lam = 0.3\n[solver]\nrtol = 1e-6\n")
    with pytest.raises(ConfigError) as info:
        load_case(nested)
    assert info.value.field == "solver" and "flat" in str(info.value)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("lamda = 0.3\n")
    with pytest.raises(ConfigError, match="unknown.toml': unknown key 'lamda'"):
        load_case(unknown)
    with pytest.raises(ConfigError, match="not found"):
        load_case(tmp_path)


@pytest.mark.unit
def test_replace_revalidates_and_rederives():
    c = Config()
    d = c.replace(a=2e-3)
    assert (d.a, d.D, d.rbar, d.h0) == pytest.approx((2e-3, 4e-3, 1e-3, 2e-4))
    assert c.a == 1e-3  # frozen original untouched
    with pytest.raises(ConfigError, match="lam"):
        c.replace(lam=1.0)
    e = c.replace(E=1e6, nu=0.0)
    assert e.E_star == pytest.approx(0.5e6)
    assert e.replace(E_star=2e6).E is None
    assert e.replace(lam=0.1).E_star == pytest.approx(0.5e6)
    with pytest.raises(AttributeError):
        c.lam = 0.5


@pytest.mark.unit
def test_to_attrs_is_hdf5_friendly_and_round_trips():
    c = Config(stop="pv:2", name="x")
    attrs = c.to_attrs()
    assert set(attrs) == set(FIELDS) | {"Vp"}
    assert attrs["E"] == "none" and attrs["nu"] == "none"
    assert attrs["mechanics"] is True and attrs["stop"] == "pv:2"
    assert attrs["Vp"] == pytest.approx(c.Vp) and attrs["E_star"] == 500e3
    assert all(isinstance(v, bool | int | float | str) for v in attrs.values())
    assert Config.from_dict({k: attrs[k] for k in FIELDS}) == c


@pytest.mark.unit
def test_numpy_scalars_are_accepted():
    np = pytest.importorskip("numpy")
    c = Config.from_dict({"Nx": np.int64(40), "lam": np.float64(0.2), "mechanics": np.bool_(0)})
    assert (c.Nx, c.lam, c.mechanics) == (40, 0.2, False)
    assert type(c.Nx) is int and type(c.mechanics) is bool


@pytest.mark.unit
def test_describe_fields_has_one_line_per_key():
    # key lines are indented, the group headings (tests/test_config_table.py) are not
    lines = [line for line in describe_fields().splitlines() if line.startswith("  ")]
    assert len(lines) == len(FIELDS)
    assert sorted(line.split()[0] for line in lines) == sorted(FIELDS)
    by_name = {line.split()[0]: line for line in lines}
    assert "in [0, 1)" in by_name["lam"]


@pytest.mark.unit
def test_config_error_pickles():
    err = pickle.loads(pickle.dumps(ConfigError("lam", "lam must be in [0, 1), got 1.2")))
    assert (err.field, str(err)) == ("lam", "lam must be in [0, 1), got 1.2")


@pytest.mark.unit
def test_config_module_imports_only_stdlib_and_numpy():
    src = (ROOT / "pnm_petsc" / "model" / "config.py").read_text()
    roots = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Import):
            roots |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])  # (its own layer: tests/test_layout.py)
    assert roots <= {"__future__", "collections", "dataclasses", "difflib", "functools", "math",
                     "numpy", "pathlib", "tomllib", "tomli", "typing"}


# ---------------------------------------------------------------------- contact law (#16)


@pytest.mark.unit
def test_contact_law_default_and_mindlin_poisson_ratio():
    assert Config().contact == "normal" and Config().nu is None
    c = Config(contact="mindlin")
    assert (c.contact, c.nu, c.mu_f, c.E_star) == ("mindlin", 0.25, 0.5, 500e3)
    # nu alone sets K_t / K_n with E_star; with E it also resolves E_star, as before
    assert Config(contact="mindlin", nu=0.3, E_star=50e3).nu == 0.3
    assert Config(contact="mindlin", E=1e6, nu=0.3).E_star == pytest.approx(1e6 / 1.82)
    assert resolve(None, ["contact=mindlin", "E_star=5e4", "nu=0.1"]).nu == 0.1
    # the derived nu is derived again, and round-trips through the run file's attributes
    assert Config(contact="mindlin").to_dict(derived=False)["nu"] is None
    attrs = Config(contact="mindlin").to_attrs()
    assert attrs["contact"] == "mindlin" and attrs["nu"] == 0.25
    assert Config.from_dict({k: None if attrs[k] == "none" else attrs[k] for k in FIELDS}) \
        == Config(contact="mindlin")


@pytest.mark.unit
@pytest.mark.parametrize("bad, field, shown", [
    ({"contact": "tangential"}, "contact", "'tangential'"),
    ({"contact": 1}, "contact", "1"),
    ({"contact": "mindlin", "nu": -0.2}, "nu", "-0.2"),
    ({"contact": "mindlin", "mu_f": 0}, "mu_f", "0"),
    ({"nu": 0.25}, "E", "0.25"),
])
def test_contact_law_errors_name_the_field(bad, field, shown):
    with pytest.raises(ConfigError) as err:
        Config.from_dict(bad)
    assert err.value.field == field and shown in str(err.value)
    if field == "contact":
        assert "'normal' or 'mindlin'" in str(err.value)


@pytest.mark.unit
def test_contact_override_is_a_string():
    assert parse_override("contact=mindlin") == ("contact", "mindlin")
    assert "normal|mindlin" in describe_fields()
