"""Run configuration: the parameters of MODEL.md, validated and with their defaults resolved.

Pure Python (stdlib and numpy only) so that option parsing and error reporting never need
MPI or PETSc, and every rank can build the same `Config` from the same inputs.

Every key is declared once, as a field of `Config` made by `_key`: its default or the rule
that derives it, its kind and range, the default as ``--help`` shows it, its meaning, its
group and whether a restart may change it. The checks (`_check`, `_validate`), the help
text (`describe_fields`), `FIELDS`, `GROUPS` and `RESTART_KEYS` all read that one table.
"""

from __future__ import annotations

import difflib
import functools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .physics import e_star_from, hertz_force_stiffness, pore_volume

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

__all__ = ["ANDERSON_SOFT_BELOW", "ANDERSON_SOFT_DEPTH", "CASES_DIR", "CONTACT_LAWS",
           "DT_MAX_UNCAPPED", "FIELDS", "GROUPS", "MINDLIN_NU", "PORE_VOLUMES", "STEP_RULES",
           "RESTART_KEYS", "Config", "ConfigError", "case_names", "describe_fields",
           "find_case", "load_case", "parse_override", "resolve", "toml_value"]

#: The shipped presets (``runs/cases`` in a checkout links here, so they install with the
#: package and ``Config.from_case("A")`` works from any directory).
CASES_DIR = Path(__file__).resolve().parent / "cases"


class ConfigError(ValueError):
    """Invalid configuration; `field` names the offending key (None if no single key)."""

    def __init__(self, field: str | None, message: str):
        super().__init__(message)
        self.field = field
        self.message = message

    def __str__(self) -> str:
        return self.message

    def __reduce__(self):
        # the default pickling would call __init__ with the message alone
        return (type(self), (self.field, self.message))


def _show(v) -> str:
    if v is None:
        return "none"
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    return repr(v.item() if isinstance(v, np.generic) else v)


def _is_none(v) -> bool:
    # "none" is how to_attrs writes None, and the only way to say None from --set
    return v is None or (isinstance(v, str) and v.strip().lower() == "none")


_INF = math.inf
#: The step window (``fill_tol``), the default for invaders at least as viscous as the
#: defender: pores whose fill time is within (1 + FILL_TOL_STABLE) of the step's first share
#: the step (model note 11; verification check 7 judged it on 128 x 128).
FILL_TOL_STABLE = 2.0
#: A ``dt_max`` (s) that never binds, for runs with ``fill_batch`` > 1: the default (the
#: time to inject 10 pore volumes, MODEL.md section 8) holds a step to about 10 pores.
DT_MAX_UNCAPPED = 1e6
#: Contact laws (MODEL.md section 6) and the Poisson ratio ``contact = "mindlin"`` takes when
#: ``nu`` is not given (K_t / K_n = 2 (1 - nu) / (2 - nu) = 6/7).
CONTACT_LAWS = ("normal", "mindlin")
MINDLIN_NU = 0.25
#: Step rules (MODEL.md section 8; docs/model-notes.md, note 17): ``event``, a coupled
#: pressure and solid solve for every step; ``front``, rounds of the event rule's fills on
#: the lagged fields of one solve, until they need a correction above ``front_eps P_inj``.
STEP_RULES = ("event", "front")
#: Pore volumes (MODEL.md section 1; docs/model-notes.md, note 18): ``fixed``, `Vp` for
#: good; ``deformed``, the void of the cell of the four particles, with its change as
#: storage in the pore's mass balance.
PORE_VOLUMES = ("fixed", "deformed")
#: Below this contact modulus (Pa) the coupling loop is Anderson-mixed by default, at
#: depth `ANDERSON_SOFT_DEPTH` (model note 10: on E* = 50 kPa the plain loop contracts by
#: only 0.7-0.95 an iteration; issue #29: E* = 15 kPa stopped with the plain loop and
#: percolated with mixing). Not with deformed pores, whose loop is split by fixed stress
#: (model note 18: mixing on top of it took 40 iterations a step where the plain split
#: took 12).
ANDERSON_SOFT_BELOW = 100e3
ANDERSON_SOFT_DEPTH = 10
_PRECISIONS = ("float32", "float64")
_STOP_FORM = "'percolation', 'pv:X' or 'time:X' with X > 0 (pore volumes or seconds)"

# ------------------------------------------------------------------ the table of keys
#: Kinds of number; a number's range is (lower, upper, interval), the interval one of
#: "[]", "[)", "()", "(]" saying whether each bound is allowed.
_NUMBER_KINDS = ("real", "int", "even")
#: The other kinds: the rule error messages state, and the short form --help shows.
_TEXT_KINDS = {
    "bool": ("true or false", "true|false"),
    "stop": (_STOP_FORM, "percolation|pv:X|time:X"),
    "name": ("a non-empty string without path separators", "string"),
    "precision": (" or ".join(map(repr, _PRECISIONS)), "|".join(_PRECISIONS)),
    "contact": (" or ".join(map(repr, CONTACT_LAWS)), "|".join(CONTACT_LAWS)),
    "steprule": (" or ".join(map(repr, STEP_RULES)), "|".join(STEP_RULES)),
    "porevolume": (" or ".join(map(repr, PORE_VOLUMES)), "|".join(PORE_VOLUMES)),
}
#: The groups of keys, in the order --help lists them.
_GROUP_NAMES = ("physics", "numerics", "run control")
_POSITIVE = (0, _INF, "()")
_NON_NEGATIVE = (0, _INF, "[)")


class _Key(NamedTuple):
    """One key's entry in the table: the metadata of its `Config` field (see `_key`)."""

    kind: str
    lo: float | None
    hi: float | None
    interval: str
    shown: str
    meaning: str  # (index 5: post/aggregate.py takes axis units from it)
    group: str
    restart: int
    derive: Callable[[dict], object] | None
    default: object


def _text(v) -> str:
    # a plain default as --help shows it: 1e-06 as 1e-6, 600.0 as 600, True as true
    if isinstance(v, str):
        return v
    if v is None or isinstance(v, bool):
        return _show(v)
    return f"{v:g}".replace("e-0", "e-").replace("e+0", "e+")


def _key(default, kind: str, bounds: tuple | None, meaning: str, *, group: str,
         shown: str | None = None, derive: Callable[[dict], object] | None = None,
         restart: int = 0):
    """Declare a configuration key: a `Config` field whose metadata is its table entry.

    Parameters
    ----------
    default : object
        The value of a key not given; None for a key that has no value unless given
        (``E``) or whose value `derive` computes. Only keys with default None accept
        None (or ``"none"``) as a value.
    kind : str
        ``"real"``, ``"int"``, ``"even"`` (an even integer), or one of `_TEXT_KINDS`.
    bounds : tuple or None
        ``(lower, upper, interval)`` of a number, the interval one of ``"[]"``, ``"[)"``,
        ``"()"``, ``"(]"``; None for the other kinds.
    meaning : str
        What the key means, for --help.
    group : str
        ``"physics"``, ``"numerics"`` or ``"run control"``.
    shown : str, optional
        The default as --help shows it (``"2a"``); by default the default's own text.
    derive : callable, optional
        The default of a key given as None: ``derive(r)`` from the dict ``r`` of the keys
        resolved so far (those before it in `FIELDS` order).
    restart : int
        0: a restart keeps the checkpoint's value. ``k > 0``: a restart may change the
        key, listed ``k``-th in `RESTART_KEYS`.

    Returns
    -------
    dataclasses.Field
        ``field(default=default, metadata={"key": _Key(...)})``.
    """
    numeric = kind in _NUMBER_KINDS
    if (group not in _GROUP_NAMES or not (numeric or kind in _TEXT_KINDS)
            or numeric != (bounds is not None) or (derive is not None and default is not None)):
        raise ValueError(f"inconsistent configuration key {meaning!r}")
    lo, hi, interval = bounds or (None, None, "")
    entry = _Key(kind, lo, hi, interval, _text(default) if shown is None else shown, meaning,
                 group, restart, derive, default)
    return field(default=default, metadata={"key": entry})


def _rule(n: str) -> str:
    k = _SPEC[n]
    if k.kind in _TEXT_KINDS:
        return _TEXT_KINDS[k.kind][0]
    up = {_INF: "", 2**63: "2**63", math.pi / 2: "pi/2"}.get(k.hi, f"{k.hi:g}")
    if not up:
        return f"{'>=' if k.interval[0] == '[' else '>'} {k.lo:g}"
    return f"in {k.interval[0]}{k.lo:g}, {up}{k.interval[1]}"


def _within(k: _Key, x) -> bool:
    return ((x >= k.lo if k.interval[0] == "[" else x > k.lo)
            and (x <= k.hi if k.interval[1] == "]" else x < k.hi))


def _check(n: str, v, r: dict):
    kind = _SPEC[n].kind
    if kind == "bool":
        if not isinstance(v, bool | np.bool_):
            raise ConfigError(n, f"{n} must be true or false, got {_show(v)}")
        return bool(v)
    if kind == "stop":
        return _stop(v, r["mu_in"])
    if kind == "name":
        if not isinstance(v, str) or not v.strip() or any(c in v for c in "/\\\0"):
            raise ConfigError(n, f"{n} must be {_rule(n)}, got {_show(v)}")
        return v
    if kind in ("precision", "contact", "steprule", "porevolume"):
        allowed = {"precision": _PRECISIONS, "contact": CONTACT_LAWS,
                   "steprule": STEP_RULES, "porevolume": PORE_VOLUMES}[kind]
        if not isinstance(v, str) or v.strip().lower() not in allowed:
            raise ConfigError(n, f"{n} must be {_rule(n)}, got {_show(v)}")
        return v.strip().lower()
    number = (int, np.integer) if kind != "real" else (int, float, np.integer, np.floating)
    if isinstance(v, bool | np.bool_) or not isinstance(v, number):
        what = "a number" if kind == "real" else "an integer"
        raise ConfigError(n, f"{n} must be {what} {_rule(n)}, got {_show(v)}")
    try:
        x = float(v) if kind == "real" else int(v)
    except OverflowError:
        x = _INF
    if kind == "real" and not math.isfinite(x):
        raise ConfigError(n, f"{n} must be a finite number, got {_show(v)}")
    if not _within(_SPEC[n], x):
        what = "" if kind == "real" else "an integer "
        raise ConfigError(n, f"{n} must be {what}{_rule(n)}, got {_show(v)}")
    if kind == "even" and x % 2:
        raise ConfigError(n, f"{n} must be even (the inlet is the 4 pores at the centre), "
                          f"got {x}")
    return x


def _stop(v, mu_in: float) -> str:
    if not isinstance(v, str):
        raise ConfigError("stop", f"stop must be {_STOP_FORM}, got {_show(v)}")
    norm = "".join(v.split()).lower()
    if norm != "percolation":
        kind, sep, num = norm.partition(":")
        try:
            x = float(num) if sep and kind in ("pv", "time") else math.nan
        except ValueError:
            x = math.nan
        if not (math.isfinite(x) and x > 0):
            raise ConfigError("stop", f"stop must be {_STOP_FORM}, got {_show(v)}")
        num = repr(x)
        norm = f"{kind}:{num.removesuffix('.0')}"
    if mu_in == 0 and norm != "percolation":
        raise ConfigError("stop", "stop must be 'percolation' when mu_in = 0: an inviscid invader "
                          "holds every invaded pore at P_inj, so past percolation the outlet "
                          f"would short the inlet; got {_show(v)}")
    return norm


def _derive(n: str, r: dict, derived: set):
    # the table's default of a key given as None; a None result leaves it None, not derived
    x = r[n] = _SPEC[n].derive(r)
    if x is not None:
        derived.add(n)
    return x


def _stiffness(r: dict, derived: set) -> None:
    es, e, nu = r["E_star"], r["E"], r["nu"]
    mindlin = r["contact"] == "mindlin"
    if e is not None and es is not None:
        raise ConfigError("E", f"give either E_star, or E and nu, not both: got E_star = {es!r} "
                          f"and E = {e!r}")
    # With contact = "mindlin" nu also sets K_t / K_n, so it may come with E_star alone.
    if (e is not None and nu is None) or (nu is not None and e is None and not mindlin):
        raise ConfigError("nu" if nu is None else "E", "E and nu go together (give either "
                          f"E_star, or E > 0 and -1 < nu < 0.5; nu alone only with contact = "
                          f"'mindlin'), got E = {_show(e)} and nu = {_show(nu)}")
    if nu is None:
        nu = _derive("nu", r, derived)
    if mindlin and nu < 0:
        raise ConfigError("nu", f"nu must be in [0, 0.5) with contact = 'mindlin' (K_t / K_n = "
                          f"2 (1 - nu) / (2 - nu)), got {nu!r}")
    if es is None:
        es = _derive("E_star", r, derived)
    if not math.isfinite(es):
        raise ConfigError("E_star", f"E_star = E / (2 (1 - nu^2)) must be finite, got {es!r} "
                          f"from E = {e!r}, nu = {nu!r}")


#: Keys whose defaults `_stiffness` derives once E and nu are known (after nu, not in turn).
_WITH_E = ("E_star", "nu")


def _validate(v: Mapping) -> tuple[dict, set]:
    """Check raw values in FIELDS order, resolving the None defaults on the way."""
    r, derived = {}, set()
    for n in FIELDS:
        k = _SPEC[n]
        if k.default is None and _is_none(v[n]):
            r[n] = None
            if k.derive is not None and n not in _WITH_E:
                x = _derive(n, r, derived)
                if not (math.isfinite(x) and _within(k, x)):
                    raise ConfigError(n, f"{n} resolved to {x!r} from its default "
                                      f"{k.shown}; give it as a finite number {_rule(n)}")
        else:
            r[n] = _check(n, v[n], r)
        if n == "h0" and r[n] >= 2 * r["a"]:
            raise ConfigError(n, f"h0 must be in (0, 2a) = (0, {2 * r['a']!r}), got {r[n]!r}")
        if n == "lam" and (1 + r["lam"]) * r["rbar"] >= r["a"]:
            raise ConfigError("rbar", "rbar must satisfy (1 + lam) * rbar < a (throats narrower "
                              f"than the particle radius), got rbar = {r['rbar']!r} with "
                              f"lam = {r['lam']!r}, a = {r['a']!r}")
        if n == "nu":
            _stiffness(r, derived)
        # (without the solid, mechanics = false, deformed pores keep Vp: nothing moves them)
        if n == "step_rule" and r["pore_volume"] == "deformed":
            if r["step_rule"] != "event":
                raise ConfigError("pore_volume", "pore_volume = 'deformed' needs step_rule = "
                                  f"'event' (the front rule's lagged rounds carry no storage), "
                                  f"got step_rule = {r['step_rule']!r}")
    return r, derived


@dataclass(frozen=True)
class Config:
    """Validated run parameters (names and meaning as in MODEL.md).

    Constructing a Config validates it and replaces the None defaults of the keys with a
    derived default (`D`, `rbar`, `h0`, `E_star`, `fill_tol`, `dt_max`, `k_stab`) by their
    resolved values; `E` and `nu` stay as given, except that ``contact = "mindlin"``
    resolves a missing `nu` to `MINDLIN_NU`. Invalid values raise `ConfigError`.

    The fields are the table of keys (`_key`: default, kind, range, default as --help shows
    it, meaning, group, restart).
    """

    Nx: int = _key(80, "even", (4, 100_000, "[]"), "pores along x", group="physics")
    Ny: int = _key(80, "even", (4, 100_000, "[]"), "pores along y", group="physics")
    a: float = _key(1e-3, "real", _POSITIVE, "particle radius (m)", group="physics",
                    shown="1e-3")
    D: float | None = _key(None, "real", _POSITIVE, "cell depth (m)", group="physics",
                           shown="2a", derive=lambda r: 2.0 * r["a"])
    rbar: float | None = _key(None, "real", _POSITIVE,
                              "mean throat radius (m), (1+lam) rbar < a", group="physics",
                              shown="a/2", derive=lambda r: r["a"] / 2.0)
    h0: float | None = _key(None, "real", _POSITIVE, "initial contact contraction (m), < 2a",
                            group="physics", shown="a/10", derive=lambda r: r["a"] / 10.0)
    lam: float = _key(0.3, "real", (0, 1, "[)"), "throat-radius disorder", group="physics")
    seed: int = _key(0, "int", (0, 2**63, "[)"), "disorder realization (HDF5 int64)",
                     group="physics")
    contact: str = _key("normal", "contact", None,
                        "contact law: normal (Hertz only) or mindlin (+ tangential springs)",
                        group="physics")
    E_star: float | None = _key(None, "real", _POSITIVE, "contact modulus E* (Pa), not with E",
                                group="physics", shown="500e3",
                                derive=lambda r: 500e3 if r["E"] is None
                                else e_star_from(r["E"], r["nu"]))
    E: float | None = _key(None, "real", _POSITIVE, "Young's modulus (Pa), with nu",
                           group="physics")
    nu: float | None = _key(None, "real", (-1, 0.5, "()"),
                            "Poisson's ratio: E* = E / (2 (1 - nu^2)); mindlin: K_t/K_n, "
                            f"default {MINDLIN_NU:g}", group="physics",
                            derive=lambda r: MINDLIN_NU if r["contact"] == "mindlin" else None)
    mu_f: float = _key(0.5, "real", _POSITIVE, "mindlin: grain friction, |T| <= mu_f F_n",
                       group="physics")
    mu_in: float = _key(28e-3, "real", _NON_NEGATIVE, "invading viscosity (Pa s), 0: inviscid",
                        group="physics", shown="28e-3")
    mu_def: float = _key(1e-3, "real", _POSITIVE, "defending viscosity (Pa s)",
                         group="physics", shown="1e-3")
    q: float = _key(1e-6, "real", _POSITIVE, "injection rate (m^3/s)", group="physics")
    sigma: float = _key(45e-3, "real", _NON_NEGATIVE, "interfacial tension (N/m)",
                        group="physics", shown="45e-3")
    theta: float = _key(0.0, "real", (0, math.pi / 2, "[)"),
                        "contact angle (rad), drainage only", group="physics")
    mechanics: bool = _key(True, "bool", None, "solve the solid (two-way coupling)",
                           group="physics")
    trapping: bool = _key(True, "bool", None, "trap enclosed defending fluid", group="physics")
    pore_volume: str = _key("fixed", "porevolume", None,
                            "fixed: Vp; deformed: the void of the deformed cell, its change "
                            "stored", group="physics")
    fill_batch: int = _key(1, "int", (1, _INF, "[]"), "pores that fill per step",
                           group="numerics")
    # The window is as accurate as one pore a step on stable fronts only (verification
    # check 7, model note 11): a less viscous invader fingers, and its fingers are chaotic;
    # an inviscid one is the invasion-percolation limit, one pore a step by definition.
    fill_tol: float | None = _key(
        None, "real", (0, 1e3, "[]"),
        "pores filling within (1 + fill_tol) x the first fill time share a step",
        group="numerics", shown=f"{FILL_TOL_STABLE:g} if mu_in >= mu_def, else 0 (one pore a step)",
        derive=lambda r: FILL_TOL_STABLE if r["mu_in"] >= r["mu_def"] > 0 else 0.0)
    step_rule: str = _key("event", "steprule", None,
                          "event: a global solve a step; front: many steps a solve",
                          group="numerics")
    front_eps: float = _key(3e-3, "real", (0, 1, "(]"),
                            "front: solve again once the lagged pressures need a correction "
                            "above front_eps P_inj", group="numerics")
    dt_max: float | None = _key(None, "real", _POSITIVE, "time-step cap (s)", group="numerics",
                                shown="10 Vp/q",
                                derive=lambda r: 10.0 * pore_volume(r["a"], r["D"]) / r["q"])
    stop: str = _key("percolation", "stop", None, "when to stop, X > 0", group="run control",
                     restart=1)
    couple_rtol: float = _key(1e-6, "real", (0, 1, "()"),
                              "coupling tolerance on max |dr| / rbar", group="numerics")
    couple_lag: float = _key(0.0, "real", (0, 1, "[)"),
                             "accept a step's first solid solve if it moves the radii less "
                             "than couple_lag rbar (staggered); 0: the converged loop",
                             group="numerics")
    couple_max_it: int = _key(100, "int", (1, _INF, "[]"), "coupling iterations per step",
                              group="numerics", restart=5)
    couple_extrapolate: bool = _key(True, "bool", None,
                                    "skip a mechanics solve whose predicted |dr| is converged",
                                    group="numerics")
    couple_anderson: int | None = _key(
        None, "int", (0, 50, "[]"), "Anderson depth of the coupling loop (soft solids), 0: "
        "plain loop", group="numerics",
        shown=f"{ANDERSON_SOFT_DEPTH} if E_star < {ANDERSON_SOFT_BELOW:g} Pa and pores fixed, "
        "else 0", derive=lambda r: ANDERSON_SOFT_DEPTH
        if r["mechanics"] and r["E_star"] < ANDERSON_SOFT_BELOW
        and r["pore_volume"] == "fixed" else 0)
    couple_relax: bool = _key(True, "bool", None,
                              "halve the loop's step while it still oscillates (soft solids)",
                              group="numerics")
    couple_newton: bool = _key(True, "bool", None,
                               "coupled Newton where the loop does not converge (soft solids)",
                               group="numerics")
    haines_drop: float = _key(0.05, "real", (0, 1, "()"),
                              "relative P_inj fall counted as Haines jump", group="run control")
    k_stab: float | None = _key(
        None, "real", _POSITIVE, "Jacobian stabilisation stiffness (N/m)", group="numerics",
        shown="1e-6 K(h0)",
        derive=lambda r: 1e-6 * float(hertz_force_stiffness(r["h0"], r["E_star"], r["a"])[1]))
    snapshot_pv: float = _key(0.05, "real", _NON_NEGATIVE, "PV between snapshots, 0: none",
                              group="run control", restart=3)
    snapshot_precision: str = _key("float32", "precision", None,
                                   "dtype of the snapshot fields s p u r_x r_y",
                                   group="run control")
    max_steps: int = _key(0, "int", (0, _INF, "[]"), "safety cap on steps, 0: none",
                          group="run control", restart=2)
    checkpoint_every_s: float = _key(600.0, "real", _NON_NEGATIVE,
                                     "wall seconds between checkpoints, 0: on SIGTERM/SIGUSR1 "
                                     "only", group="run control", restart=4)
    name: str = _key("run", "name", None, "run name", group="run control")
    # which fields were resolved from defaults, so that replace() derives them afresh
    _derived: frozenset = field(default=frozenset(), init=False, repr=False, compare=False)

    def __post_init__(self):
        values, derived = _validate({n: getattr(self, n) for n in FIELDS})
        for n, x in values.items():
            object.__setattr__(self, n, x)
        object.__setattr__(self, "_derived", frozenset(derived))

    @classmethod
    def from_dict(cls, d: Mapping) -> Config:
        """Build a validated Config from a flat mapping of field names to values.

        Parameters
        ----------
        d : Mapping
            Keys from `FIELDS`; missing keys take their defaults.

        Returns
        -------
        Config

        Raises
        ------
        ConfigError
            On the first unknown key or invalid value, in `FIELDS` order.
        """
        if not isinstance(d, Mapping):
            raise ConfigError(None, f"configuration must be a table of key = value pairs, "
                              f"got {type(d).__name__}")
        _check_keys(d)
        return cls(**d)

    def replace(self, **kw) -> Config:
        """Return a re-validated copy with some fields changed.

        Fields that were resolved from defaults are derived again (``replace(a=2e-3)``
        also doubles the default `D`); giving `E_star` drops `E` and `nu` and vice versa.
        """
        base = {n: getattr(self, n) for n in FIELDS if n not in self._derived}
        return Config.from_dict(_merge(base, kw))

    @classmethod
    def from_case(cls, case: str | Path | None = None, /, **overrides) -> Config:
        """The defaults, then a case file, then keyword overrides: ``resolve`` for Python.

        Parameters
        ----------
        case : str, Path or None
            A preset name (``"A"``, ``"small"``, see `case_names`) or a case file path
            (found by `find_case`); None for the defaults alone.
        **overrides
            Configuration keys and values, as Python values (``lam=0.5``, ``stop="pv:2"``,
            ``mechanics=False``); None selects a key's default (``dt_max=None``), as
            ``--set dt_max=none`` does.

        Returns
        -------
        Config

        Raises
        ------
        ConfigError
            The same checks and messages as the command line; a bad value from the case
            file says so (``case file 'A': lam must be ...``).

        Examples
        --------
        >>> Config.from_case("A", lam=0.5, Nx=40).Nx
        40
        """
        return _layered(case, overrides, None)

    @classmethod
    def from_file(cls, path: str | Path, /, **overrides) -> Config:
        """Like `from_case`, for a case file only (no lookup among the presets).

        Raises
        ------
        ConfigError
            No such file, unreadable or malformed TOML, a bad key or value.
        """
        if not Path(path).is_file():
            raise ConfigError(None, f"case file '{path}' not found (Config.from_case also "
                                    f"looks among the presets: {', '.join(case_names())})")
        return _layered(path, overrides, None)

    @classmethod
    def from_toml(cls, text: str, /, **overrides) -> Config:
        """Parse case-file text (what `to_toml` writes), then apply keyword overrides.

        Raises
        ------
        ConfigError
            Malformed TOML, a table, an unknown key or a bad value.
        """
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(None, f"not valid TOML: {err}") from None
        _check_table(data, "")
        return _layered(data, overrides, None)

    def to_dict(self, derived: bool = True) -> dict:
        """Every key and its value (JSON-friendly: numbers, booleans, strings, None).

        Parameters
        ----------
        derived : bool
            True: the resolved values of the keys that came from their defaults (``D``,
            ``rbar``, ...). False: those keys as None, so that `from_dict` derives them
            again (``replace(a=...)`` then still rescales ``D``).

        Returns
        -------
        dict
            ``Config.from_dict(cfg.to_dict(derived)) == cfg`` either way.
        """
        return {n: None if not derived and n in self._derived else getattr(self, n)
                for n in FIELDS}

    def to_toml(self) -> str:
        """This configuration as a case file: every key given, the derived ones as comments.

        ``Config.from_toml(cfg.to_toml()) == cfg``, and the keys that came from their
        defaults stay derived (the file writes them as comments).
        """
        lines = [f"# pnm_petsc case {self.name!r}: {self.Nx} x {self.Ny} pores "
                 "(written by Config.to_toml)"]
        for n in FIELDS:
            v = getattr(self, n)
            if n in self._derived:
                lines.append(f"# {n} = {toml_value(v)}  (derived)")
            elif v is not None:
                lines.append(f"{n} = {toml_value(v)}")
        return "\n".join(lines) + "\n"

    def to_overrides(self) -> list[str]:
        """The ``--set`` values that make this configuration from the defaults.

        Returns
        -------
        list of str
            ``key=value`` for every key given (not derived) whose value differs from the
            default; ``resolve(None, cfg.to_overrides()) == cfg``.
        """
        base = Config()
        return [f"{n}={toml_value(getattr(self, n))}" for n in FIELDS
                if n not in self._derived and getattr(self, n) is not None
                and getattr(self, n) != getattr(base, n)]

    def __str__(self) -> str:
        width = max(len(n) for n in FIELDS)
        lines = [f"Config {self.name!r}: {self.Nx} x {self.Ny} pores, stop at {self.stop}"]
        for n in FIELDS:
            v = getattr(self, n)
            text = "none" if v is None else toml_value(v)
            lines.append(f"  {n:<{width}} = {text}" + ("  (derived)" if n in self._derived
                                                       else ""))
        return "\n".join(lines)

    def to_attrs(self) -> dict:
        """Every field as an HDF5-friendly scalar (None as "none"), plus derived `Vp`."""
        out = {n: "none" if getattr(self, n) is None else getattr(self, n) for n in FIELDS}
        out["Vp"] = self.Vp
        return out

    @property
    def Vp(self) -> float:
        """Pore volume ``4 a^2 D (1 - pi/6)`` (m^3)."""
        return pore_volume(self.a, self.D)

    @property
    def n_pores(self) -> int:
        """Number of pores, ``Nx * Ny``."""
        return self.Nx * self.Ny

    @property
    def stop_kind(self) -> str:
        """'percolation', 'pv' or 'time'."""
        return self.stop.partition(":")[0]

    @property
    def stop_value(self) -> float | None:
        """Injected pore volumes or seconds at which to stop; None for percolation."""
        num = self.stop.partition(":")[2]
        return float(num) if num else None


#: The table: each key's entry (`_key`), in field order.
_SPEC = {f.name: f.metadata["key"] for f in fields(Config) if "key" in f.metadata}
FIELDS = list(_SPEC)
#: The keys of each group ("physics", "numerics", "run control"), in `FIELDS` order.
GROUPS = {g: tuple(n for n in FIELDS if _SPEC[n].group == g) for g in _GROUP_NAMES}
#: Keys a restart may change (run control); the physics stays that of the checkpoint.
RESTART_KEYS = tuple(sorted((n for n in FIELDS if _SPEC[n].restart),
                            key=lambda n: _SPEC[n].restart))


def _checked_init(init):
    # An unknown keyword is a ConfigError naming the closest key, as in case files and
    # --set, rather than the TypeError of the generated __init__.
    @functools.wraps(init)
    def __init__(self, *args, **kw):
        _check_keys(kw)
        init(self, *args, **kw)

    return __init__


Config.__init__ = _checked_init(Config.__init__)


def toml_value(v) -> str:
    """A configuration value as TOML, which is also how ``--set`` reads it.

    Parameters
    ----------
    v : bool, int, float or str

    Returns
    -------
    str
        ``true``, ``0.5``, ``"pv:2"``: ``parse_override(f"key={toml_value(v)}")`` gives ``v``.
    """
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)  # the shortest text that reads back as the same number
    if isinstance(v, str):
        special = {'"': '\\"', "\\": "\\\\"}
        return '"' + "".join(special.get(c) or (f"\\u{ord(c):04x}" if ord(c) < 32
                                                or ord(c) == 127 else c) for c in v) + '"'
    raise TypeError(f"no TOML form for {v!r}")


def describe_fields() -> str:
    """The configuration keys for --help, under their group headings.

    Returns
    -------
    str
        For each group of `GROUPS` a heading line (``physics:``), then one line per key:
        name, default, allowed values and meaning.
    """
    lines = []
    width = max(len(n) for n in FIELDS) + 2
    for group, names in GROUPS.items():
        lines.append(f"{group}:")
        for n in names:
            k = _SPEC[n]
            rule = (_TEXT_KINDS[k.kind][1] if k.kind in _TEXT_KINDS
                    else {"even": "even int ", "int": "int "}.get(k.kind, "") + _rule(n))
            lines.append(f"  {n:<{width}}{k.shown:<12}{rule:<26}{k.meaning}")
    return "\n".join(lines)


def _check_keys(keys, where: str = "") -> None:
    lower = {n.lower(): n for n in FIELDS}
    for key in keys:
        if key in FIELDS:
            continue
        text = str(key)
        close = ([lower[text.lower()]] if text.lower() in lower
                 else difflib.get_close_matches(text, FIELDS, n=1))
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise ConfigError(text, f"{where}unknown key {text!r} ({hint}known keys: "
                          f"{', '.join(FIELDS)})")


def _merge(base: Mapping, layer: Mapping) -> dict:
    # a later layer that sets the stiffness one way overrides an earlier one set the other way
    out = dict(base)
    if "E_star" in layer:
        # nu goes with E; alone (contact = "mindlin": K_t / K_n) it stays with E_star
        for n in ("E", "nu") if "E" in out else ("E",):
            if n not in layer:
                out.pop(n, None)
    if "E" in layer and "E_star" not in layer:
        out.pop("E_star", None)
    out.update(layer)
    return out


def case_names() -> list[str]:
    """Names of the shipped case presets (``A`` ... ``T``, ``inviscid``, ``small``, ...)."""
    return sorted(p.stem for p in CASES_DIR.glob("*.toml"))


def find_case(name: str | Path, near: Sequence[str | Path] = ()) -> Path:
    """The case file a name means: the one rule every command and the API use.

    Parameters
    ----------
    name : str or Path
        A path to a case file; or a name looked up, with and without ``.toml``, in each
        directory of `near` (e.g. a study file's directory), then among the presets
        (`case_names`), so ``"A"``, ``"A.toml"`` and ``"runs/cases/A.toml"`` all find
        case A.
    near : sequence of str or Path
        Directories searched before the presets.

    Raises
    ------
    ConfigError
        No such file or preset (the message lists the presets).
    """
    p = Path(name)
    if p.is_file():
        return p
    stem = p.name[:-5] if p.name.endswith(".toml") else p.name
    for d in near:
        for cand in (Path(d) / p, Path(d) / f"{stem}.toml"):
            if cand.is_file():
                return cand
    preset = CASES_DIR / f"{stem}.toml"
    if len(p.parts) == 1 and preset.is_file():
        return preset
    raise ConfigError(None, f"case file '{name}' not found (presets: "
                            f"{', '.join(case_names())})")


def load_case(path: str | Path) -> dict:
    """Read a flat TOML case file.

    Parameters
    ----------
    path : str or Path
        The file, or a preset name (see `find_case`).

    Returns
    -------
    dict
        The top-level keys (not yet validated beyond the key names).

    Raises
    ------
    ConfigError
        Missing or unreadable file, malformed TOML, a nested table or an unknown key.
    """
    p = find_case(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except OSError as err:
        raise ConfigError(None, f"case file '{path}' cannot be read: {err.strerror}") from None
    except UnicodeDecodeError as err:
        raise ConfigError(None, f"case file '{path}' is not UTF-8 text: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(None, f"case file '{path}' is not valid TOML: {err}") from None
    _check_table(data, f"case file '{path}': ")
    return data


def _check_table(data: Mapping, where: str) -> None:
    for key, value in data.items():
        if isinstance(value, dict):
            raise ConfigError(key, f"{where}'{key}' is a table, but case files are flat "
                              "(key = value lines only, no [sections] or dotted keys)")
    _check_keys(data, where=where)


def parse_override(text: str) -> tuple[str, object]:
    """Parse one ``--set key=value`` override.

    The value is read as a TOML value (``lam=0.5``, ``mechanics=false``, ``stop="pv:2"``);
    if that fails it is taken as a number if it reads as one, else as the raw string, so
    ``stop=pv:2`` works. `stop` and `name` always get a string; ``none`` selects a default.

    Returns
    -------
    (str, object)
        The key and the parsed value.

    Raises
    ------
    ConfigError
        No ``=``, an empty key, or an unknown key.
    """
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not key:
        raise ConfigError(None, f"override {text!r} must have the form key=value, e.g. lam=0.5")
    _check_keys([key], where=f"--set {text!r}: ")
    try:
        parsed = tomllib.loads(f"v = {raw}")
    except tomllib.TOMLDecodeError:
        parsed = {}
    value = parsed["v"] if len(parsed) == 1 else raw
    if _SPEC[key].kind in _TEXT_KINDS.keys() - {"bool"}:  # the string kinds
        return key, value if isinstance(value, str) else raw
    if value is raw:
        try:
            value = float(raw)
        except ValueError:
            pass
    return key, value


def resolve(case_path: str | Path | None, overrides: Sequence[str] = ()) -> Config:
    """Defaults, then the case file, then the overrides in order; validated.

    Parameters
    ----------
    case_path : str, Path or None
        Case file (see `load_case`), or None for the defaults alone.
    overrides : sequence of str
        ``key=value`` strings (see `parse_override`); later ones win.

    Returns
    -------
    Config

    Raises
    ------
    ConfigError
        The message says whether the bad value came from the case file or from --set.
    """
    return _layered(case_path, dict(parse_override(t) for t in overrides), "--set")


def _layered(case, layer: Mapping, layer_src: str | None) -> Config:
    """Defaults, the case (a file or preset name, an already read table, or None), then
    ``layer``; an error names where its value came from (``layer_src`` None: unprefixed)."""
    if isinstance(case, Mapping):
        table, where = dict(case), "case"
    else:
        table, where = (load_case(case) if case is not None else {}), f"case file '{case}'"
    try:
        return Config.from_dict(_merge(table, layer))
    except ConfigError as err:
        if err.field in layer:
            if layer_src is None:
                raise
            src = layer_src
        elif err.field in table:
            src = where
        else:
            raise
        raise ConfigError(err.field, f"{src}: {err.message}") from None
