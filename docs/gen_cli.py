"""Write docs/cli.md from the CLI's own --help, so the reference cannot drift.

Run: .venv/bin/python docs/gen_cli.py   (tests/test_cli.py checks the file is current)
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

HEADER = """# Command reference

Generated from `hgcli … --help` by `docs/gen_cli.py`; do not edit by hand. The guides in
this folder explain each command with worked examples.
"""


def command_paths() -> list[list[str]]:
    import typer

    from hgcli.cli import app

    root = typer.main.get_command(app)
    paths: list[list[str]] = [[]]

    # typer vendors its own click, so groups are recognised by their sub-commands.
    def walk(cmd: object, prefix: list[str]) -> None:
        commands = getattr(cmd, "commands", None)
        if isinstance(commands, dict):
            for name in sorted(commands):
                paths.append([*prefix, name])
                walk(commands[name], [*prefix, name])

    walk(root, [])
    return paths


def render() -> str:
    from typer.testing import CliRunner

    from hgcli.cli import app

    os.environ["COLUMNS"] = "100"
    os.environ["TERMINAL_WIDTH"] = "100"
    runner = CliRunner()
    parts = [HEADER]
    for path in command_paths():
        result = runner.invoke(app, [*path, "--help"], prog_name="hgcli", terminal_width=100,
                               color=False)
        title = " ".join(["hgcli", *path])
        text = "\n".join(line.rstrip() for line in result.output.splitlines())
        parts.append(f"## `{title}`\n\n```text\n{text.strip()}\n```\n")
    return "\n".join(parts)


def main() -> int:
    target = Path(__file__).with_name("cli.md")
    target.write_text(render())
    sys.stdout.write(f"wrote {target}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
