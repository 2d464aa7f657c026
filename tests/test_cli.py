"""The CLI frame: help everywhere, a reference that matches it, light start-up, versions."""

from __future__ import annotations

import runpy
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hgcli import __version__
from hgcli.cli import app

DOCS = Path(__file__).resolve().parents[1] / "docs"
COMMANDS = ["ingest", "simulate", "register", "guide", "replay", "export", "run", "demo",
            "robot"]


def _gen() -> dict[str, object]:
    return runpy.run_path(str(DOCS / "gen_cli.py"))


def test_every_command_has_help_and_is_in_the_reference() -> None:
    gen = _gen()
    paths = gen["command_paths"]()  # type: ignore[operator]
    names = {" ".join(p) for p in paths}
    assert set(COMMANDS) <= names and {"robot show", "robot fk"} <= names
    runner = CliRunner()
    reference = (DOCS / "cli.md").read_text()
    for path in paths:
        result = runner.invoke(app, [*path, "--help"])
        assert result.exit_code == 0, path
        assert "Usage:" in result.output
        title = " ".join(["hgcli", *path])
        assert f"## `{title}`" in reference, f"{title} missing from docs/cli.md"


def test_reference_is_generated_from_current_help() -> None:
    rendered = _gen()["render"]()  # type: ignore[operator]
    assert (DOCS / "cli.md").read_text() == rendered, "run: python docs/gen_cli.py"


def test_help_imports_no_heavy_library() -> None:
    code = (
        "import sys\n"
        "sys.argv = ['hgcli', '--help']\n"
        "from hgcli.cli import main\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "heavy = [m for m in ('numpy', 'scipy', 'open3d', 'trimesh', 'yourdfpy', 'rerun',\n"
        "         'rosbags', 'mcap', 'ruckig', 'numba', 'small_gicp') if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert "HEAVY []" in out.stdout


def test_version() -> None:
    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0 and result.output.strip() == f"hgcli {__version__}"


@pytest.mark.parametrize("args", [["robot", "fk", "kr5_arc"], ["no-such-command"],
                                  ["robot", "show"]])
def test_usage_errors_exit_2(args: list[str]) -> None:
    assert CliRunner().invoke(app, args).exit_code == 2
