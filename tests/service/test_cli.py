"""The ``haulwise`` CLI package (service/cli/): every command and flag of the README's CLI table exists,
``--help`` imports nothing heavy, and the flag choices kept in the CLI (so ``--help`` stays light) equal
the enums they stand for."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from service.cli import admin as admin_cli
from service.cli import build_parser, drivermodel, lifecycle

README = Path(__file__).resolve().parents[2] / "README.md"
HEAVY = ("numpy", "pandas", "sqlalchemy", "fastapi", "pydantic", "scipy", "pipelines", "service.db")


def _subtree(p: argparse.ArgumentParser) -> tuple[set[str], set[str]]:
    """Option strings and subcommand names anywhere below parser ``p``."""
    options: set[str] = set()
    names: set[str] = set()
    for action in p._actions:
        options.update(action.option_strings)
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                names.add(name)
                o, n = _subtree(child)
                options |= o
                names |= n
    return options, names


def _readme_rows() -> list[list[str]]:
    """The backticked groups of each row of the README's CLI table."""
    text = README.read_text()
    table = text.split("## CLI (`haulwise …`)", 1)[1].split("\n## ", 1)[0]
    rows = [ln for ln in table.splitlines() if ln.startswith("| `")]
    return [re.findall(r"`([^`]+)`", ln.split(" | ")[0]) for ln in rows]


def _subcommands(words: list[str]) -> list[str]:
    """The leading subcommand words of a README usage (``upgrade | downgrade`` → both; stops at a flag)."""
    out = []
    for w in words:
        if w == "|":
            continue
        if not re.fullmatch(r"[a-z][a-z0-9-]*", w):
            break
        out.append(w)
    return out


def test_every_readme_command_and_flag_exists() -> None:
    parser = build_parser()
    top = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    rows = _readme_rows()
    assert len(rows) >= 15
    for groups in rows:
        command = groups[0].split()[0]
        assert command in top, command
        options, names = _subtree(top[command])
        for g in groups:
            words = g.split()
            for name in _subcommands(words[1:] if words[0] == command else words):
                assert name in names, (command, name)
            for flag in re.findall(r"--[a-z][a-z0-9-]*", g):
                assert flag in options, (command, flag)


@pytest.mark.parametrize("argv", [["--help"], ["whatif", "--help"], ["admin", "create-truck", "--help"]])
def test_help_imports_nothing_heavy(argv: list[str]) -> None:
    code = (
        "import sys\n"
        "from service.cli import main\n"
        f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r} or m in {HEAVY!r}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]", out


def test_choices_kept_in_the_cli_are_the_enums() -> None:
    from pipelines.drivermodel.aap import Framework
    from pipelines.drivermodel.fitting import FitMethod
    from pipelines.drivermodel.tasks import WEIGHT_NAMES, TaskKind
    from service.models import Role
    from service.retention.service import DEFAULT_RETENTION_DAYS

    assert tuple(t.value for t in TaskKind) == drivermodel.TASKS
    assert tuple(m.value for m in FitMethod) == drivermodel.FIT_METHODS
    assert tuple(f.value for f in Framework) == drivermodel.FRAMEWORKS
    assert drivermodel.WEIGHT_NAMES == WEIGHT_NAMES
    assert tuple(r.value for r in Role) == admin_cli.ROLES
    assert lifecycle.DEFAULT_RETENTION_DAYS == DEFAULT_RETENTION_DAYS


def test_the_cli_holds_no_sql() -> None:
    """Commands call use cases; queries live in the domains' repositories."""
    cli = Path(__file__).resolve().parents[2] / "service" / "cli"
    for path in cli.glob("*.py"):
        text = path.read_text()
        for word in ("select(", "sqlalchemy", ".execute(", ".scalar(", "session.get("):
            assert word not in text, f"{path.name} uses {word}"


def test_console_script_entry_point(tmp_path: Any) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "service.cli", "admin", "--help"], capture_output=True, text=True, check=False
    )
    assert r.returncode == 0 and "create-fleet" in r.stdout
