"""Architecture rule: the driver-model numerics never import the service layer, SQLAlchemy or FastAPI."""

from __future__ import annotations

import ast
from pathlib import Path

import pipelines.drivermodel as pkg

FORBIDDEN = ("service", "sqlalchemy", "fastapi")


def test_drivermodel_imports_no_service_code() -> None:
    for path in Path(pkg.__file__).parent.glob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            for n in names:
                assert n.split(".")[0] not in FORBIDDEN, f"{path.name} imports {n}"


def test_public_functions_are_documented() -> None:
    import inspect

    from pipelines.drivermodel import aap, cycles, fitting, mpc, nmpc, pedal, sessions, tasks, vehicle, whatif

    for mod in (aap, cycles, fitting, mpc, nmpc, pedal, sessions, tasks, vehicle, whatif):
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if inspect.isfunction(obj) or inspect.isclass(obj):
                assert obj.__doc__, f"{mod.__name__}.{name} has no docstring"
