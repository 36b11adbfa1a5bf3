"""`make install` installs what the code imports: a missing package fails here, not on a
user's machine.

Every third-party module that ``pnm_petsc/``, ``tests/`` or ``bench/`` imports (``import``
statements and ``pytest.importorskip``, whose skip would hide a missing install) must come
from a package the Makefile installs: a Debian package named in ``DEBIAN_PACKAGES`` or a
hard dependency of one (``Depends``/``Pre-Depends``, recursively), or a PyPI distribution
named in ``PIP_TEST_PACKAGES`` or required by one. A Debian module counts the package
that owns its files *and* the one that owns the ``.pth`` file putting its directory on
``sys.path``: that is how ``import petsc4py`` comes from the selector package
``python3-petsc4py`` and not from the PETSc build that ships its files.
"""

import ast
import importlib.metadata
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SOURCES = ("pnm_petsc", "tests", "bench")


def imported_modules():
    """``{top-level module: first file importing it}`` for third-party modules."""
    found = {}
    # the repository's own modules (a test imports bench/analysis.py as ``analysis``)
    local = {f[:-3] for sub in SOURCES for _, _, files in os.walk(os.path.join(ROOT, sub))
             for f in files if f.endswith(".py")}
    for sub in SOURCES:
        for dirpath, _, files in os.walk(os.path.join(ROOT, sub)):
            for f in sorted(files):
                if not f.endswith(".py"):
                    continue
                path = os.path.join(dirpath, f)
                with open(path, encoding="utf-8") as fh:
                    tree = ast.parse(fh.read(), path)
                for name in _imports(tree):
                    top = name.split(".")[0]
                    if top in sys.stdlib_module_names or top in local or top == "pnm_petsc":
                        continue
                    found.setdefault(top, os.path.relpath(path, ROOT))
    return found


def _imports(tree):
    optional = set()  # imports in an `except ImportError:` handler are fallbacks
    for node in ast.walk(tree):
        if isinstance(node, ast.Try):
            for h in node.handlers:
                if isinstance(h.type, ast.Name) and h.type.id in ("ImportError",
                                                                  "ModuleNotFoundError"):
                    optional |= {id(n) for stmt in h.body for n in ast.walk(stmt)}
    for node in ast.walk(tree):
        if id(node) in optional:
            continue
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "importorskip" and node.args
              and isinstance(node.args[0], ast.Constant)):
            yield node.args[0].value


def makefile_list(name):
    """The words of a Makefile variable (continuation lines joined, quotes removed)."""
    with open(os.path.join(ROOT, "Makefile"), encoding="utf-8") as fh:
        text = fh.read().replace("\\\n", " ")
    m = re.search(rf"^{name}\s*:?=(.*)$", text, re.M)
    assert m, f"Makefile defines no {name}"
    return [w.strip("\"'") for w in m.group(1).split()]


def _requirement_name(spec):
    return re.split(r"[\s<>=!~;\[]", spec, maxsplit=1)[0]


def _norm(name):
    return re.sub(r"[-_.]+", "-", name).lower()


def debian_closure(names):
    """Installed packages reachable from ``names`` through Depends and Pre-Depends."""
    out = subprocess.run(["dpkg-query", "-W", "-f",
                          "${db:Status-Abbrev}\t${Package}\t${Provides}\t${Depends}, "
                          "${Pre-Depends}\n"], capture_output=True, text=True, check=True)
    deps, provides = {}, {}
    for line in out.stdout.splitlines():
        status, pkg, prov, dep = line.split("\t")
        if not status.startswith("ii"):
            continue
        deps[pkg] = [[_requirement_name(a.strip()).split(":")[0] for a in alt.split("|")]
                     for alt in dep.split(",") if alt.strip()]
        for p in prov.split(","):
            if p.strip():
                provides.setdefault(_requirement_name(p.strip()), []).append(pkg)
    seen, todo = set(), list(names)
    while todo:
        pkg = todo.pop()
        for real in [pkg] + provides.get(pkg, []):
            if real in deps and real not in seen:
                seen.add(real)
                todo += [a for alts in deps[real] for a in alts]
    return seen


def pip_closure(specs):
    """Normalised names of the distributions ``specs`` name and everything they require."""
    from packaging.requirements import Requirement

    seen, todo = set(), [_requirement_name(s) for s in specs]
    while todo:
        name = _norm(todo.pop())
        if name in seen:
            continue
        seen.add(name)
        try:
            reqs = importlib.metadata.requires(name) or []
        except importlib.metadata.PackageNotFoundError:
            continue
        for r in reqs:
            req = Requirement(r)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(req.name)
    return seen


def dpkg_owner(path):
    """The Debian package owning ``path`` (its real path tried too), or None."""
    for p in dict.fromkeys((path, os.path.realpath(path))):
        out = subprocess.run(["dpkg-query", "-S", p], capture_output=True, text=True)
        if out.returncode == 0:
            return out.stdout.split(":")[0].split(",")[0].strip()
    return None


_PTH_SCAN = """
import json, os, site, sys
found = {}
for d in sys.argv[1:]:
    for f in sorted(os.listdir(d)) if os.path.isdir(d) else []:
        if f.endswith(".pth"):
            before = list(sys.path)
            site.addpackage(d, f, set())
            found[os.path.join(d, f)] = [os.path.realpath(p) for p in sys.path
                                         if p not in before]
            sys.path[:] = before
print(json.dumps(found))
"""


def pth_owners(entry):
    """Debian packages whose ``.pth`` files put directory ``entry`` on ``sys.path``.

    A ``.pth`` file may name a directory or run an ``import`` line that appends one (as
    Debian's ``petsc4py.pth`` does): each is processed by :func:`site.addpackage` in a
    fresh interpreter without ``site``, and the directories it added are compared.
    """
    sites = sorted({sysconfig.get_paths()["purelib"], "/usr/lib/python3/dist-packages"})
    out = subprocess.run([sys.executable, "-S", "-c", _PTH_SCAN, *sites],
                         capture_output=True, text=True, check=True)
    target = os.path.realpath(entry)
    return {owner for pth, added in json.loads(out.stdout).items() if target in added
            for owner in [dpkg_owner(pth)] if owner}


def test_the_scan_finds_the_stack():
    mods = imported_modules()
    for name in ("petsc4py", "mpi4py", "numpy", "h5py", "scipy", "matplotlib", "pytest",
                 "vtkmodules"):
        assert name in mods, f"{name} not seen as imported: the scan is broken"
    assert "tomli" not in mods  # imported only as a fallback (Python < 3.11)


@pytest.mark.skipif(shutil.which("dpkg-query") is None,
                    reason="not a Debian system: make install does not apply")
def test_every_imported_module_comes_from_a_package_make_install_installs():
    debian = debian_closure(makefile_list("DEBIAN_PACKAGES"))
    pip = pip_closure(makefile_list("PIP_TEST_PACKAGES"))
    venv = os.path.realpath(sys.prefix)
    dists = importlib.metadata.packages_distributions()
    problems = []
    for mod, where in sorted(imported_modules().items()):
        spec = importlib.util.find_spec(mod)
        if spec is None or not spec.origin:
            problems.append(f"{mod} (imported by {where}) is not installed at all")
            continue
        origin = spec.origin
        if os.path.realpath(origin).startswith(venv + os.sep) and sys.prefix != sys.base_prefix:
            names = {_norm(d) for d in dists.get(mod, [])}
            if not names & pip:
                problems.append(f"{mod} (imported by {where}) comes from pip distribution(s) "
                                f"{sorted(names)}, not named in or required by "
                                "PIP_TEST_PACKAGES")
            continue
        needed = set()
        owner = dpkg_owner(origin)
        if owner is None:
            problems.append(f"{mod} (imported by {where}): {origin} belongs to no Debian "
                            "package and to no pip distribution of the venv")
            continue
        needed.add(owner)
        entry = origin
        for _ in range(mod.count(".") + (2 if spec.submodule_search_locations else 1)):
            entry = os.path.dirname(entry)
        needed |= pth_owners(entry)
        missing = sorted(needed - debian)
        if missing:
            problems.append(f"{mod} (imported by {where}) needs Debian package(s) "
                            f"{', '.join(missing)}, not in DEBIAN_PACKAGES nor a hard "
                            "dependency of one")
    assert not problems, "\n".join(problems)
