"""The package's layout: layers that import only downwards, documented subpackages, and a
README module table that lists every module.

Layers, bottom first: ``model`` (no PETSc, no MPI), ``post`` (no PETSc, no MPI),
``solver``, ``running``, ``verify``, then the top-level modules (``cli``, ``api``). Every
import counts, also those inside functions.
"""

import ast
import os
import re

import pytest

pytestmark = pytest.mark.unit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, "pnm_petsc")
LAYERS = ("model", "post", "solver", "running", "verify")
TOP = len(LAYERS)
#: Third-party modules a layer must not import (anywhere, lazily included).
FORBIDDEN = {"model": {"petsc4py", "mpi4py", "h5py", "scipy", "matplotlib"},
             "post": {"petsc4py", "mpi4py"}}


def modules():
    """``(dotted name below pnm_petsc, path)`` of every module of the package."""
    for dirpath, _, files in os.walk(PKG):
        if "__pycache__" in dirpath:
            continue
        for f in sorted(files):
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(dirpath, f), PKG)[:-3]
                yield rel.replace(os.sep, "."), os.path.join(dirpath, f)


def layer(dotted):
    first = dotted.split(".")[0]
    return LAYERS.index(first) if first in LAYERS else TOP


def imports(name, path):
    """``(target dotted below pnm_petsc or None, top-level third-party name, line)``."""
    package = name.split(".")[:-1]  # for "model.__init__" that is the package itself
    with open(path, encoding="utf-8") as fh:
        tree = ast.parse(fh.read(), path)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package[: len(package) - (node.level - 1)]
            mod = (node.module or "").split(".") if node.module else []
            target = ".".join(base + mod)
            if not mod:  # from . import x, y: each may be a module
                for a in node.names:
                    yield ".".join(base + [a.name]), None, node.lineno
            else:
                yield target, None, node.lineno
        elif isinstance(node, ast.ImportFrom) and node.module:
            if node.module.startswith("pnm_petsc"):
                yield node.module[len("pnm_petsc."):], None, node.lineno
            else:
                yield None, node.module.split(".")[0], node.lineno
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("pnm_petsc"):
                    yield a.name[len("pnm_petsc."):], None, node.lineno
                else:
                    yield None, a.name.split(".")[0], node.lineno


def test_no_layer_imports_one_above_it():
    problems = []
    for name, path in modules():
        own = layer(name)
        for target, third, line in imports(name, path):
            rel = os.path.relpath(path, ROOT)
            if target is not None and target != "" and layer(target) > own:
                problems.append(f"{rel}:{line} imports pnm_petsc.{target} (layer "
                                f"{layer(target)} above {own})")
            first = name.split(".")[0]
            if third in FORBIDDEN.get(first, ()):
                problems.append(f"{rel}:{line} imports {third}, which {first}/ may not")
    assert not problems, "\n".join(problems)


def test_the_check_sees_a_violation(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from ..solver.lattice import Lattice\n    import petsc4py\n")
    found = list(imports("model.bad", str(bad)))
    assert ("solver.lattice", None, 2) in found and (None, "petsc4py", 3) in found
    assert layer("solver.lattice") > layer("model.bad")


@pytest.mark.parametrize("sub", LAYERS)
def test_every_subpackage_says_what_lives_there_and_what_it_may_import(sub):
    with open(os.path.join(PKG, sub, "__init__.py"), encoding="utf-8") as fh:
        doc = ast.get_docstring(ast.parse(fh.read()))
    assert doc and "May import" in doc, f"{sub}/__init__.py says nothing of what it may import"


def test_the_readme_module_table_lists_every_module():
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        readme = fh.read()
    table = readme[readme.index("## How it works"):]
    table = table[: table.index("\n\n", table.index("| subpackage |"))]
    listed = set(re.findall(r"`([a-z_*]+\.py)`", table))
    missing = []
    for name, path in modules():
        if name.startswith("verify.") or name.endswith("__init__"):
            continue  # the verification is one row; packages are their subpackage's row
        base = os.path.basename(path)
        if base not in listed and not any(
                "*" in pat and re.fullmatch(pat.replace("*", ".*"), base) for pat in listed):
            missing.append(name)
    assert not missing, f"modules missing from README's 'How it works' table: {missing}"
