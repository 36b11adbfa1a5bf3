"""The configuration's table of keys is its single source: the `Config` fields' metadata.

Validation rules, defaults (plain and derived), the --help text, the groups and the keys a
restart may change all come from it, and no other table of keys exists beside it.
"""

import ast
import math
from dataclasses import MISSING, fields
from pathlib import Path

import pytest

from pnm_petsc.model import config
from pnm_petsc.model.config import (
    FIELDS,
    GROUPS,
    RESTART_KEYS,
    Config,
    ConfigError,
    describe_fields,
    parse_override,
)

ROOT = Path(__file__).resolve().parents[1]
INTERVALS = ("[]", "[)", "()", "(]")
NUMBER_KINDS = ("real", "int", "even")
TEXT_KINDS = ("bool", "stop", "name", "precision", "contact", "steprule", "porevolume")


def entries():
    """``(name, dataclass field, table entry)`` of every configuration key."""
    return [(f.name, f, f.metadata["key"]) for f in fields(Config) if f.name in FIELDS]


def help_rule(name):
    """The allowed values the --help line of a key shows (``in [0, 1)``, ``true|false``)."""
    k = next(k for n, _, k in entries() if n == name)
    line = next(li for li in describe_fields().splitlines() if li.split()[0] == name)
    # name, default, rule, meaning (a long default such as fill_tol's overruns its column)
    rest = line.strip().removeprefix(name).strip().removeprefix(k.shown)
    rule = rest.removesuffix(k.meaning).strip()
    return rule.removeprefix("even ").removeprefix("int ")


@pytest.mark.unit
def test_fields_are_the_table_in_their_order():
    assert FIELDS == ["Nx", "Ny", "a", "D", "rbar", "h0", "lam", "seed", "contact", "E_star",
                      "E", "nu", "mu_f", "mu_in", "mu_def", "q", "sigma", "theta", "mechanics",
                      "trapping", "pore_volume", "fill_batch", "fill_tol", "step_rule",
                      "front_eps", "dt_max",
                      "stop", "couple_rtol", "couple_lag", "couple_max_it",
                      "couple_extrapolate", "couple_anderson", "couple_relax",
                      "couple_newton", "haines_drop", "k_stab", "snapshot_pv",
                      "snapshot_precision", "max_steps", "checkpoint_every_s", "name"]
    # every init field is a key, and only keys carry a table entry
    assert [f.name for f in fields(Config) if f.init] == FIELDS
    assert [f.name for f in fields(Config) if "key" in f.metadata] == FIELDS


@pytest.mark.unit
def test_every_key_has_kind_range_default_help_and_group():
    for name, f, k in entries():
        assert f.default is not MISSING and k.default == f.default, name
        assert k.kind in NUMBER_KINDS + TEXT_KINDS, name
        if k.kind in NUMBER_KINDS:
            assert k.interval in INTERVALS and k.lo < k.hi, name
        else:
            assert (k.lo, k.hi, k.interval) == (None, None, ""), name
        assert isinstance(k.shown, str) and k.shown.strip(), name
        assert isinstance(k.meaning, str) and k.meaning.strip(), name
        assert k.group in GROUPS, name
        assert isinstance(k.restart, int) and k.restart >= 0, name
        # only a key with no plain default has a derived one
        assert k.derive is None or k.default is None, name


@pytest.mark.unit
def test_plain_defaults_are_what_help_shows_and_what_config_holds():
    c = Config()
    for name, _, k in entries():
        if k.default is None:
            continue
        assert getattr(c, name) == k.default and name not in c._derived, name
        if k.kind == "bool":
            assert k.shown == ("true" if k.default else "false"), name
        elif k.kind in NUMBER_KINDS:
            assert float(k.shown) == k.default, name  # "1e-3", "500e3" styles read back
        else:
            assert k.shown == k.default, name


@pytest.mark.unit
@pytest.mark.parametrize("cfg", [Config(), Config(a=2e-3, q=1e-8, mu_in=1e-4),
                                 Config(contact="mindlin"), Config(E=1e6, nu=0.3),
                                 Config(mu_in=0.0)], ids=["defaults", "rescaled", "mindlin",
                                                         "E-nu", "inviscid"])
def test_derived_defaults_come_from_the_table(cfg):
    table = {name: k for name, _, k in entries()}
    assert cfg._derived <= {n for n, k in table.items() if k.derive is not None}
    resolved = cfg.to_dict()
    for name in cfg._derived:
        assert table[name].derive(resolved) == getattr(cfg, name), name
    # a derived key written as None is derived again
    assert cfg.to_dict(derived=False) == {n: None if n in cfg._derived else v
                                          for n, v in resolved.items()}


@pytest.mark.unit
def test_the_defaults_derive_every_derivable_key_but_nu():
    derivable = {name for name, _, k in entries() if k.derive is not None}
    assert derivable == {"D", "rbar", "h0", "E_star", "nu", "fill_tol", "dt_max", "k_stab",
                         "couple_anderson"}
    assert Config()._derived == derivable - {"nu"}  # nu: only with contact = "mindlin"
    assert Config(contact="mindlin")._derived == derivable


def _literal_field_names(tree):
    """Each literal collection or ``dict(...)`` call naming 4 or more keys, by line."""
    names = set(FIELDS)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            elts = [e for e in node.keys if e is not None]
        elif isinstance(node, ast.Tuple | ast.List | ast.Set):
            elts = node.elts
        elif isinstance(node, ast.Call) and getattr(node.func, "id", "") == "dict":
            elts = [ast.Constant(kw.arg) for kw in node.keywords]
        else:
            continue
        hits = [e.value for e in elts if isinstance(e, ast.Constant) and e.value in names]
        if len(hits) >= 4:
            found.append((node.lineno, hits))
    return found


@pytest.mark.unit
@pytest.mark.parametrize("module", ["pnm_petsc/model/config.py", "pnm_petsc/cli.py"])
def test_no_second_table_of_keys(module):
    # the old _SPEC, _DEFAULTS, _NULLABLE, _STR_FIELDS and RESTART_KEYS were such literals
    assert _literal_field_names(ast.parse((ROOT / module).read_text())) == []


@pytest.mark.unit
def test_each_derived_default_is_written_once():
    tree = ast.parse((ROOT / "pnm_petsc" / "model" / "config.py").read_text())
    derive_args = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "_key":
            derive_args += [kw.value for kw in node.keywords if kw.arg == "derive"]
    lambdas = [node for node in ast.walk(tree) if isinstance(node, ast.Lambda)
               and [a.arg for a in node.args.args] == ["r"]]
    # every rule of the form lambda r: ... is the derive= of one key's declaration
    assert sorted(map(id, lambdas)) == sorted(map(id, derive_args))
    assert len(derive_args) == sum(k.derive is not None for _, _, k in entries())
    # the default contact modulus: one number, in its key's rule
    assert sum(isinstance(n, ast.Constant) and n.value == 500e3 for n in ast.walk(tree)) == 1


@pytest.mark.unit
def test_restart_keys_come_from_the_table():
    assert RESTART_KEYS == ("stop", "max_steps", "snapshot_pv", "checkpoint_every_s",
                            "couple_max_it")
    flagged = {name: k.restart for name, _, k in entries() if k.restart}
    assert set(flagged) == set(RESTART_KEYS)
    assert [flagged[n] for n in RESTART_KEYS] == list(range(1, len(RESTART_KEYS) + 1))


@pytest.mark.unit
def test_groups_partition_the_keys_in_field_order():
    assert tuple(GROUPS) == ("physics", "numerics", "run control")
    listed = [n for names in GROUPS.values() for n in names]
    assert sorted(listed) == sorted(FIELDS) and len(listed) == len(FIELDS)
    table = {name: k for name, _, k in entries()}
    for group, names in GROUPS.items():
        assert list(names) == [n for n in FIELDS if table[n].group == group]
    assert set(RESTART_KEYS) <= set(GROUPS["run control"]) | {"couple_max_it"}


@pytest.mark.unit
def test_help_has_one_line_per_key_under_its_group():
    table = {name: k for name, _, k in entries()}
    groups, current = {}, None
    for line in describe_fields().splitlines():
        if not line.startswith(" "):
            assert line.endswith(":")
            current = line[:-1]
            groups[current] = []
            continue
        assert current is not None, line
        name = line.split()[0]
        groups[current].append(name)
        k = table[name]
        assert line.startswith(f"  {name} ") and line.endswith(k.meaning), line
        assert f" {k.shown}" in line, line
    assert groups == {g: list(names) for g, names in GROUPS.items()}


@pytest.mark.unit
def test_range_errors_state_the_rule_help_shows():
    for name, _, k in entries():
        if k.kind not in NUMBER_KINDS:
            continue
        step = 0.5 if k.kind == "real" else 1
        outside = [k.lo if k.interval[0] == "(" else k.lo - step]
        if math.isfinite(k.hi):
            outside.append(k.hi if k.interval[1] == ")" else k.hi + step)
        for value in outside:
            with pytest.raises(ConfigError) as err:
                Config.from_dict({name: value})
            assert err.value.field == name, (name, value, str(err.value))
            assert str(err.value).startswith(f"{name} must be "), str(err.value)
            assert f"{help_rule(name)}, got " in str(err.value), (name, str(err.value))


@pytest.mark.unit
def test_only_keys_without_a_plain_default_take_none():
    for name, _, k in entries():
        if k.default is None:
            assert getattr(Config.from_dict({name: "none"}), name) == getattr(Config(), name)
        else:
            with pytest.raises(ConfigError) as err:
                Config.from_dict({name: None})
            assert err.value.field == name


@pytest.mark.unit
def test_string_kinds_parse_as_strings_from_set():
    for name, _, k in entries():
        _, value = parse_override(f"{name}=1e3")
        if k.kind in TEXT_KINDS and k.kind != "bool":
            assert value == "1e3", name
        else:
            assert value == 1e3 and isinstance(value, float), name


@pytest.mark.unit
@pytest.mark.parametrize("args, kw", [
    ((1.0, "real", None, "no range"), {"group": "physics"}),
    ((True, "bool", (0, 1, "[]"), "a range"), {"group": "physics"}),
    ((1.0, "real", (0, 1, "[]"), "unknown group"), {"group": "solver"}),
    ((1.0, "complex", (0, 1, "[]"), "unknown kind"), {"group": "physics"}),
    ((1.0, "real", (0, 1, "[]"), "default and rule"), {"group": "physics",
                                                       "derive": lambda r: 2.0}),
])
def test_an_inconsistent_entry_is_refused_at_import(args, kw):
    with pytest.raises(ValueError, match="inconsistent configuration key"):
        config._key(*args, **kw)


@pytest.mark.unit
def test_soft_solids_mix_the_coupling_loop_by_default():
    # issue #29 item 6: what the soft-solid table needed is what the plain command gets
    assert Config().couple_anderson == 0  # case A keeps MODEL.md's plain loop
    assert Config(E_star=99e3).couple_anderson == 10
    assert Config(E_star=100e3).couple_anderson == 0
    assert Config(E_star=15e3, mechanics=False).couple_anderson == 0
    assert Config(E_star=15e3, couple_anderson=0).couple_anderson == 0  # the user wins
