"""The package's layout is its architecture: rooms, what each may import, and a core that can
be copied alone.

gcmlite's rooms, lowest first: ``provenance`` (where results live and what made them), ``core``
(the memory people copy: torch and numpy only), ``memories`` (the models GCM is compared with),
``worlds`` (the environments), ``rl`` (the PPO harness), then ``experiments``, ``bench`` and
``plots``. A room imports only from the rooms below it that it names here, so the import graph
has no cycles between rooms, and none inside a room either.
"""
from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "gcmlite"

#: room -> the rooms it may import from (besides itself).
ALLOWED = {
    "provenance": set(),
    "core": set(),
    "memories": {"core"},
    "worlds": {"provenance"},
    "rl": {"core", "memories", "worlds", "provenance"},
    "experiments": {"rl", "worlds", "provenance"},
    "bench": {"core", "memories", "rl", "experiments", "provenance"},
    "plots": {"core", "worlds", "experiments"},
    "__init__": {"core", "memories"},
}
#: Third-party packages the core may import; everything else it imports is the standard library.
CORE_THIRD_PARTY = {"torch", "numpy"}
MAX_LINES = 420  # "no module much over 400 lines"


def modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package."""
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found[name] = path
    return found


def imports_of(name: str, path: Path) -> tuple[set[str], set[str]]:
    """(gcmlite modules, top-level outside packages) that a module imports, at any depth."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    inside, outside = set(), set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module
            # `from . import x` imports module x when x is one; otherwise a name of the package.
            targets = [f"{stem}.{a.name}" for a in node.names] + [stem]
        else:
            continue
        for t in targets:
            (inside if t.split(".")[0] == "gcmlite" else outside).add(t if t.startswith("gcmlite") else t.split(".")[0])
    known = modules()
    resolved = set()
    for t in inside:
        while t not in known and "." in t:
            t = t.rpartition(".")[0]
        if t in known and t != name:
            resolved.add(t)
    return resolved, outside


def room(name: str) -> str:
    parts = name.split(".")
    return "__init__" if len(parts) == 1 else parts[1]


GRAPH = {name: imports_of(name, path)[0] for name, path in modules().items()}


def test_every_module_belongs_to_a_room():
    assert {room(n) for n in GRAPH} == set(ALLOWED)


@pytest.mark.parametrize("name", sorted(GRAPH))
def test_a_room_imports_only_the_rooms_below_it(name):
    wrong = {m for m in GRAPH[name] if room(m) != room(name) and room(m) not in ALLOWED[room(name)]}
    assert not wrong, f"{name} ({room(name)}) imports {sorted(wrong)}; it may import {sorted(ALLOWED[room(name)])}"


def test_no_import_cycles():
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(name, path):
        state[name] = 1
        for m in sorted(GRAPH[name]):
            # A package's __init__ re-exporting its own modules is not a cycle through them.
            if m.startswith(name + "."):
                continue
            if state.get(m) == 1:
                pytest.fail("import cycle: " + " -> ".join(path + [m]))
            if m not in state:
                visit(m, path + [m])
        state[name] = 2

    for name in sorted(GRAPH):
        if name not in state:
            visit(name, [name])


@pytest.mark.parametrize("name", sorted(GRAPH))
def test_no_module_is_much_over_400_lines(name):
    lines = len(modules()[name].read_text().splitlines())
    assert lines <= MAX_LINES, f"{name} has {lines} lines"


def test_the_core_imports_torch_numpy_and_the_standard_library_only():
    for name, path in modules().items():
        if room(name) != "core":
            continue
        inside, outside = imports_of(name, path)
        assert all(m.startswith("gcmlite.core") for m in inside), (name, inside)
        third = outside - set(sys.stdlib_module_names) - {"__future__"}
        assert third <= CORE_THIRD_PARTY, f"{name} imports {sorted(third - CORE_THIRD_PARTY)}"


BLOCKER = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {blocked!r}:
            raise ImportError('blocked: ' + name)
sys.meta_path.insert(0, Block())
"""


def run_python(code: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=300)


def test_the_core_folder_works_copied_alone(tmp_path):
    """Copied into another project under another name, the core folder is a working memory,
    with nothing else of gcmlite and none of the book's packages importable."""
    shutil.copytree(PACKAGE / "core", tmp_path / "mymemory", ignore=shutil.ignore_patterns("__pycache__"))
    blocked = {"gcmlite", "gymnasium", "matplotlib", "scipy", "pandas"}  # (torch itself imports tqdm)
    code = BLOCKER.format(blocked=blocked) + """
import torch
from mymemory import GCM, GraphState, TemporalPrior, LearnedPrior
gcm = GCM(4, 8, prior=TemporalPrior([1, 2]))
x = torch.randn(2, 5, 4, requires_grad=True)
y, state = gcm(x)
y.sum().backward()
step, state2 = gcm(torch.randn(2, 1, 4), state)
assert isinstance(state2, GraphState) and y.shape == (2, 5, 8) and x.grad is not None
print('ok')
"""
    done = run_python(code, tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_importing_gcmlite_loads_neither_the_worlds_nor_the_plots():
    code = ("import sys, gcmlite\n"
            "print(sorted(m for m in ('gymnasium', 'matplotlib', 'gcmlite.rl', 'gcmlite.worlds') "
            "if m in sys.modules))")
    done = run_python(code, ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_pyproject_installs_the_core_with_torch_and_numpy_only():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = lambda reqs: {r.split(">")[0].split("=")[0].split("<")[0].split("[")[0].strip() for r in reqs}  # noqa: E731
    assert names(project["dependencies"]) == CORE_THIRD_PARTY
    extras = project["optional-dependencies"]
    assert {"gymnasium", "tqdm"} <= names(extras["rl"])
    assert {"matplotlib", "jupyter-book", "nbval"} <= names(extras["book"])
    # Every pinned requirement of the book is in some extra, so `pip install .[book]` is the book.
    pinned = names(line for line in (ROOT / "requirements.txt").read_text().splitlines()
                   if line.strip() and not line.startswith("#"))
    assert pinned <= names(project["dependencies"]) | names(r for reqs in extras.values() for r in reqs)
    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    assert packages == {"find": {"include": ["gcmlite*"]}}
