"""The kernel-signature convention (as mujoco_warp's): every ``@wp.kernel`` in kernels/ groups its
parameters under the comments ``# Model:``, ``# Data in:`` and ``# Data out:``, in that order, each group
optional but none empty, and every parameter under one of them. Model: constants of the robot, world
and settings; Data in: what the kernel reads; Data out: what it writes (and may read). A group comment
may go on after its colon (e.g. to say that a struct which carries the model is also written)."""

import ast
import io
import re
import tokenize
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KERNELS = sorted((ROOT / "kernels").glob("*.py"))
GROUPS = ("Model", "Data in", "Data out")
GROUP_RE = re.compile(r"#\s*(Model|Data in|Data out)\s*:")


def _is_kernel(dec: ast.expr) -> bool:
    f = dec.func if isinstance(dec, ast.Call) else dec
    return isinstance(f, ast.Attribute) and f.attr == "kernel" and isinstance(f.value, ast.Name) and f.value.id == "wp"


def kernels(path: Path):
    """(name, def line, [(param, line)], [(group, line)]) of every @wp.kernel in ``path``."""
    src = path.read_text()
    comments = [
        (tok.start[0], tok.string)
        for tok in tokenize.generate_tokens(io.StringIO(src).readline)
        if tok.type == tokenize.COMMENT
    ]
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.FunctionDef) and any(_is_kernel(d) for d in node.decorator_list):
            params = [(a.arg, a.lineno) for a in node.args.posonlyargs + node.args.args + node.args.kwonlyargs]
            end = node.body[0].lineno
            groups = [
                (m.group(1), line) for line, text in comments if node.lineno <= line < end for m in [GROUP_RE.match(text)] if m
            ]
            yield node.name, node.lineno, params, groups


def problems(path: Path, name: str, lineno: int, params, groups) -> list[str]:
    shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name
    where = f"{shown}:{lineno} kernel {name}"
    if not groups:
        return [f"{where}: no '# Model:' / '# Data in:' / '# Data out:' comment among its parameters"]
    out = []
    names = [g for g, _ in groups]
    if len(set(names)) < len(names):
        out.append(f"{where}: a group appears twice: {names}")
    if names != sorted(names, key=GROUPS.index):
        out.append(f"{where}: groups out of order {names} (expected the order {list(GROUPS)})")
    first = groups[0][1]
    ungrouped = [p for p, line in params if line < first]
    if ungrouped:
        out.append(f"{where}: parameters before the first group comment: {ungrouped}")
    for (g, line), nxt in zip(groups, [ln for _, ln in groups[1:]] + [10**9]):
        if not any(line < pl < nxt for _, pl in params):
            out.append(f"{where}: group '# {g}:' (line {line}) has no parameter")
    return out


def test_every_kernel_groups_its_parameters():
    found, bad = 0, []
    for path in KERNELS:
        for name, lineno, params, groups in kernels(path):
            found += 1
            bad += problems(path, name, lineno, params, groups)
    assert found >= 20, f"only {found} @wp.kernel found in kernels/: the parser misses some"
    assert not bad, "kernel signatures without the '# Model:' / '# Data in:' / '# Data out:' groups:\n" + "\n".join(bad)


def test_the_check_catches_each_kind_of_fault(tmp_path):
    """The checker itself: a kernel without groups, out of order, a parameter before the first group and
    an empty group are each reported with the kernel's name and file."""
    cases = {
        "none": "def k(a: int, b: int):\n    pass\n",
        "order": "def k(\n    # Data out:\n    a: int,\n    # Model:\n    b: int,\n):\n    pass\n",
        "before": "def k(\n    a: int,\n    # Data in:\n    b: int,\n):\n    pass\n",
        "empty": "def k(\n    # Model:\n    # Data in:\n    b: int,\n):\n    pass\n",
        "good": "def k(\n    # Model: a struct, also written\n    a: int,\n    # Data out:\n    b: int,\n):\n    pass\n",
    }
    for case, body in cases.items():
        p = tmp_path / f"_sig_check_{case}.py"
        p.write_text("import warp as wp\n\n\n@wp.kernel\n" + body)
        got = [m for k in kernels(p) for m in problems(p, *k)]
        if case == "good":
            assert got == [], got
        else:
            assert len(got) >= 1 and all(f"_sig_check_{case}.py:5 kernel k" in m for m in got), (case, got)
