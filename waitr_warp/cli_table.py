"""The README's "Every option" table, generated from the command line itself (typer/click).

``python -m waitr_warp.cli_table`` prints the table; ``--write`` rewrites README.md between the
markers ``<!-- options:begin -->`` and ``<!-- options:end -->``; ``--check`` exits 1 when README.md
differs. The help strings in ``waitr_warp/cli.py`` are the single source: ``waitr COMMAND --help``
and the table say the same.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

BEGIN, END = "<!-- options:begin -->", "<!-- options:end -->"
README = Path(__file__).resolve().parent.parent / "README.md"
# the order of the table; a command not listed here comes after these
ORDER = ("run", "study", "worlds generate", "show", "bench", "demo", "not")
UPDATE = ".venv/bin/python -m waitr_warp.cli_table --write"

_DEFAULT = re.compile(r"\s*\\?\[default: (.*)\]\s*$")


def commands() -> list:
    """[(name, click command)] of every leaf command of ``waitr``, in table order."""
    import click  # noqa: F401  (typer's click: the commands' own classes are used below)
    import typer.main

    from waitr_warp.cli import app

    root = typer.main.get_command(app)
    ctx = root.context_class(root, info_name="waitr")
    out = []

    def walk(group, prefix):
        for name in group.list_commands(ctx):
            cmd = group.get_command(ctx, name)
            full = f"{prefix}{name}"
            if getattr(cmd, "hidden", False):
                continue
            if hasattr(cmd, "list_commands"):
                walk(cmd, full + " ")
            else:
                out.append((full, cmd))

    walk(root, "")
    rank = {n: i for i, n in enumerate(ORDER)}
    return sorted(out, key=lambda nc: (rank.get(nc[0], len(ORDER)), nc[0]))


def _plain(text: str) -> str:
    """Help text as shown: Rich escapes removed, one line."""
    return " ".join(text.replace("\\[", "[").split())


def _names(p) -> str:
    if p.param_type_name == "argument":
        return f"`{p.name.upper()}`"
    names = ", ".join(f"`{o}`" for o in p.opts)
    if getattr(p, "secondary_opts", None):
        names = f"`{' / '.join(p.opts + p.secondary_opts)}`"
    return names


def _default(p, help_text: str) -> tuple[str, str]:
    """(default shown in the table, help text without its ``[default: ...]``)."""
    m = _DEFAULT.search(help_text)
    if m:
        return m.group(1), help_text[: m.start()].rstrip()
    if p.required:
        return "required", help_text
    d = p.default
    if isinstance(d, bool) or (getattr(p, "is_flag", False) and not getattr(p, "secondary_opts", None)):
        return ("on" if d else "off"), help_text
    if d is None or d == "":
        return "-", help_text
    return f"`{d}`", help_text


def rows() -> list[tuple[str, str, str, str]]:
    """(command, option, default, meaning) for every visible parameter of every command."""
    out = []
    for name, cmd in commands():
        first = True
        for p in cmd.params:
            if getattr(p, "hidden", False) or p.name == "help":
                continue
            default, meaning = _default(p, _plain(p.help or ""))
            out.append((f"`{name}`" if first else "", _names(p), default, meaning))
            first = False
    return out


def table() -> str:
    """The markdown table (no markers)."""
    lines = ["| command | option | default | meaning |", "|---|---|---|---|"]
    for r in rows():
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in r) + " |")
    return "\n".join(lines) + "\n"


def rewrite(text: str) -> str:
    """``text`` (README.md) with the table between the markers replaced by :func:`table`."""
    i, j = text.find(BEGIN), text.find(END)
    if i < 0 or j < i:
        raise ValueError(f"README.md lacks the markers {BEGIN} ... {END}")
    return text[: i + len(BEGIN)] + "\n" + table() + text[j:]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--write" in argv:
        README.write_text(rewrite(README.read_text()))
        print(f"wrote {README}")
        return 0
    if "--check" in argv:
        text = README.read_text()
        if rewrite(text) != text:
            print(f"README.md's option table differs from --help: run {UPDATE}", file=sys.stderr)
            return 1
        return 0
    sys.stdout.write(table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
