"""The import graph of waitr_warp/ and kernels/ looks down only (issue 22, item 3).

Every ``.py`` under ``waitr_warp/`` and ``kernels/`` (``kernels/x.py`` is ``waitr_warp.kernels.x``) is
parsed with :mod:`ast`; every import counts, those inside functions too. The tests assert:

(a) no circle among modules;
(b) every import goes to a module of the same or a lower layer of :data:`LAYERS`;
(c) no module imports another module's private name (``from X import _name``, ``X._name`` on an
    imported module);
(d) ``kernels/`` imports only warp (and its own modules): no numpy, no host code;
(e) no production module imports the numpy test oracle (``tests/oracle/``, imported by the tests as
    ``oracle``) and there is no ``waitr_warp.reference`` any more; the one module that loads the oracle at
    run time, from a source checkout's tests/, is the bench's reach stage (it times it: :data:`ORACLE_LOADERS`).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "waitr_warp"

#: The layers, lowest first: (name, module prefixes, why it sits there). A module belongs to the layer of
#: its longest matching prefix; it may import modules of its own layer or of a lower one.
LAYERS = (
    (
        "device",
        ("waitr_warp.kernels",),
        "Warp functions and kernels, the design card: they import only warp and each other, so every host "
        "layer may launch them and none of them knows the host.",
    ),
    (
        "base",
        ("waitr_warp.errors", "waitr_warp.interrupt", "waitr_warp.launch"),
        "the error types, the Ctrl-C guard and the direct CPU launcher of a recorded Warp launch: no robot, "
        "no plan; every layer above uses them.",
    ),
    (
        "description",
        (
            "waitr_warp",
            "waitr_warp.checks",
            "waitr_warp.api_checks",
            "waitr_warp.options",
            "waitr_warp.model",
            "waitr_warp.scenes.geometry",
            "waitr_warp.scenes.scenario",
            "waitr_warp.scenes.worlds",
        ),
        "what the robot, its payload, the uncertainty and the world are (the package's re-exports, models, "
        "scenario parsing, input checks, geometry, random worlds): data every later stage reads.",
    ),
    (
        "reachability",
        ("waitr_warp.reachability",),
        "the reachable sets (PZ trajectory, FK, RNEA, constraint PZs in the arena) of a described robot "
        "(their numpy oracle is the tests', tests/oracle/).",
    ),
    (
        "rows",
        ("waitr_warp.reachability.collision", "waitr_warp.planning.host_rows"),
        "constraint rows made from the reachable sets: the collision rows against the obstacles and the "
        "host-side row values the solvers slice; they know sets, not the planner.",
    ),
    (
        "planning",
        ("waitr_warp.planning",),
        "the plan (desired trajectory, Bernstein coefficients), the NLP over the rows, the planners, the "
        "solve pool, the HLPs and the PZ certificate of a plan.",
    ),
    (
        "tracking",
        ("waitr_warp.tracking",),
        "the robust control law and its bounds around the plan's desired state: arithmetic on the model, no simulator.",
    ),
    ("sim", ("waitr_warp.sim",), "MuJoCo (C and Warp) running a controller on the world, and the monitor that measures it."),
    (
        "trials",
        ("waitr_warp.trials.protocol", "waitr_warp.trials.run", "waitr_warp.trials.record"),
        "one trial of WAITR/ARMOUR: plan, track, simulate, judge by the protocol, record.",
    ),
    (
        "systems",
        ("waitr_warp.armtd", "waitr_warp.reactive", "waitr_warp.trials.reactive"),
        "the other methods as complete systems on the layers below (ARMTD on the Fetch, NoT's reactive QP), "
        "each run as trials of the study.",
    ),
    (
        "study",
        ("waitr_warp.trials.study", "waitr_warp.trials.lockstep", "waitr_warp.trials.service", "waitr_warp.trials.ray_service"),
        "many trials of every method (process, lockstep and service drivers): above every system it runs.",
    ),
    (
        "entry",
        (
            "waitr_warp.cli",
            "waitr_warp.cli_table",
            "waitr_warp.api",
            "waitr_warp.demo",
            "waitr_warp.bench",
            "waitr_warp.show",
            "waitr_warp.armtd.cli",
        ),
        "what a person or an importer calls: the command line, the Engine, the demo, the benchmarks and "
        "`waitr show` (it draws any scene, ARMTD's included).",
    ),
)

#: production modules that load the tests' oracle at run time (importlib, from a source checkout): what they time
ORACLE_LOADERS = ("waitr_warp.bench.reach",)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[0] == "kernels":
        parts = [PACKAGE] + parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


FILES = {_module_name(p): p for d in (PACKAGE, "kernels") for p in sorted((ROOT / d).rglob("*.py"))}


def _known(name: str) -> str | None:
    """The longest prefix of a dotted name that is one of our modules."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        cand = ".".join(parts[:i])
        if cand in FILES:
            return cand
    return None


def _imports(mod: str):
    """(line, text, raw, target, name) of every import in ``mod`` (inside functions too): ``raw`` the dotted
    module as written (resolved when relative), ``target`` the module of ours it loads (None: another
    package), ``name`` the imported name when it is not itself a module (None otherwise)."""
    path = FILES[mod]
    tree = ast.parse(path.read_text(), str(path))
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                out.append((node.lineno, f"import {a.name}", a.name, _known(a.name), None))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                full = ".".join(base + ([node.module] if node.module else []))
            else:
                full = node.module
            for a in node.names:
                text = f"from {'.' * node.level}{node.module or ''} import {a.name}"
                sub = f"{full}.{a.name}"
                target = sub if sub in FILES else _known(full)
                out.append((node.lineno, text, full, target, None if sub in FILES else a.name))
    return out


def _aliases(mod: str) -> dict[str, str]:
    """Local names bound to our modules (``import a.b as x``, ``from a import b [as x]`` with a.b a module)."""
    path = FILES[mod]
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out = {}
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.asname and a.name in FILES:
                    out[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")[: len(package.split(".")) - (node.level - 1)] if node.level else []
            full = ".".join(base + ([node.module] if node.module else []))
            for a in node.names:
                if f"{full}.{a.name}" in FILES:
                    out[a.asname or a.name] = f"{full}.{a.name}"
    return out


def _where(mod: str, line: int, text: str) -> str:
    return f"{FILES[mod].relative_to(ROOT)}:{line}: {text}"


def layer_of(mod: str) -> int:
    best, level = -1, None
    for i, (_, prefixes, _) in enumerate(LAYERS):
        for p in prefixes:
            if (mod == p or mod.startswith(p + ".")) and len(p) > best:
                best, level = len(p), i
    assert level is not None, f"{mod} is in no layer of LAYERS"
    return level


def _edges():
    for mod in FILES:
        for line, text, raw, target, _ in _imports(mod):
            if target is not None and target != mod:
                yield mod, target, line, text


def test_the_graph_is_seen():
    """Guards against a vacuous pass: the parser finds the package's imports, lazy ones included."""
    edges = {(a, b) for a, b, _, _ in _edges()}
    assert len(FILES) > 80 and len(edges) > 200
    assert ("waitr_warp.planning.planner", "waitr_warp.planning.nlp") in edges
    assert ("waitr_warp.planning.planner", "waitr_warp.planning.solve_pool") in edges  # a lazy import
    assert ("waitr_warp.kernels.rnea", "waitr_warp.kernels.pz") in edges  # a relative import


def test_every_module_has_a_layer():
    for mod in FILES:
        layer_of(mod)


def test_no_circles():
    graph: dict[str, set[str]] = {m: set() for m in FILES}
    where = {}
    for a, b, line, text in _edges():
        graph[a].add(b)
        where.setdefault((a, b), _where(a, line, text))
    # Tarjan's strongly connected components
    index, low, stack, on, comps, counter = {}, {}, [], set(), [], [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    msgs = []
    for comp in comps:
        inside = [where[(a, b)] for a in comp for b in sorted(graph[a]) if b in comp]
        msgs.append(f"circle among {', '.join(comp)}:\n    " + "\n    ".join(inside))
    assert not msgs, "\n".join(msgs)


def test_imports_look_down():
    bad = []
    for a, b, line, text in _edges():
        la, lb = layer_of(a), layer_of(b)
        if lb > la:
            bad.append(f"{_where(a, line, text)}  ({LAYERS[la][0]} imports {b}, layer {LAYERS[lb][0]})")
    assert not bad, "imports that run back up:\n" + "\n".join(bad)


def test_no_private_names_across_modules():
    bad = []
    for mod in FILES:
        for line, text, raw, target, name in _imports(mod):
            if target is not None and target != mod and name is not None and name.startswith("_") and not name.startswith("__"):
                bad.append(_where(mod, line, text))
        aliases = _aliases(mod)
        for node in ast.walk(ast.parse(FILES[mod].read_text())):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
                and node.value.id in aliases
                and aliases[node.value.id] != mod
            ):
                bad.append(_where(mod, node.lineno, f"{node.value.id}.{node.attr} ({aliases[node.value.id]})"))
    assert not bad, "private names of other modules:\n" + "\n".join(bad)


def test_kernels_import_only_warp():
    bad = []
    for mod in FILES:
        if not mod.startswith(f"{PACKAGE}.kernels"):
            continue
        for line, text, raw, target, _ in _imports(mod):
            top = raw.split(".")[0]
            ok = top in ("warp", "__future__") or (target is not None and target.startswith(f"{PACKAGE}.kernels"))
            if not ok:
                bad.append(_where(mod, line, text))
    assert not bad, "kernels/ imports other than warp and kernels/:\n" + "\n".join(bad)


def test_production_code_does_not_import_the_oracle():
    assert not (ROOT / PACKAGE / "reference").exists(), "the numpy oracle lives in tests/oracle/"
    bad = []
    for mod in FILES:
        for line, text, raw, _, _ in _imports(mod):
            if raw is not None and raw.split(".")[0] in ("oracle", "tests"):
                bad.append(_where(mod, line, text))
        src = FILES[mod].read_text()
        if ('"oracle.' in src or "'oracle." in src) and mod not in ORACLE_LOADERS:
            bad.append(f"{FILES[mod].relative_to(ROOT)}: loads the oracle by name")
    assert not bad, "production modules importing the test oracle (tests/oracle/):\n" + "\n".join(bad)


@pytest.mark.parametrize("name,prefixes,why", LAYERS)
def test_layers_are_explained(name, prefixes, why):
    assert prefixes and len(why) > 20


def _package(mod: str) -> str:
    """The top-level folder of waitr_warp a module lives in (``waitr_warp`` itself for a top-level file)."""
    parts = mod.split(".")
    return parts[1] if len(parts) > 2 else PACKAGE


def test_no_folder_imports_back():
    """Folder by folder too (what a maintainer sees in the tree): no two folders of waitr_warp/ import each
    other, so the folders themselves stack in one order."""
    pairs: dict = {}
    for mod in FILES:
        src = _package(mod)
        for line, text, _, target, _ in _imports(mod):
            if target is None or target.startswith("waitr_warp.kernels"):
                continue
            dst = _package(target)
            if dst != src and src != PACKAGE and dst != PACKAGE:
                pairs.setdefault((src, dst), _where(mod, line, text))
    both = sorted(f"{a} <-> {b}: {pairs[(a, b)]} / {pairs[(b, a)]}" for a, b in pairs if (b, a) in pairs and a < b)
    assert not both, "folders that import each other:\n" + "\n".join(both)
