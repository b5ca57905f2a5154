"""Import contracts over the whole tree (issue 20): the layer order, no cycles, a plain ``pipelines``.

Every ``import`` of every module of ``service/`` and ``pipelines/`` counts, including imports inside
functions and under ``TYPE_CHECKING`` (a cycle hidden in a function is still a cycle). The contracts:

1. **Layers** (top to bottom; a module imports its own layer or lower ones, never higher)::

       service                                     HTTP, auth, persistence, jobs, CLI
       pipelines.flows, pipelines.batch            compositions the worker, CLI and batch runner call
       pipelines.{trip,fleet,drivermodel,emulator,can}   the numerics, by domain
       pipelines core (signals, archive, tripdata, truck, columns, jsonsafe, …)

   The domain packages are independent of each other, except ``drivermodel → fleet`` (a what-if
   predicts fuel with the truck's fitted maps; driver models sit on the fleet fits).
2. **A plain library**: ``pipelines`` never imports ``service``, SQLAlchemy, FastAPI, Starlette, uvicorn
   or pydantic.
3. **No cycles** between modules; :data:`KNOWN_CYCLES` lists the ones still to remove (each must still
   exist, so the list only shrinks).
4. **The CLI and the endpoints hold no SQL**: ``service/cli/*`` and ``service/*/endpoints.py`` never
   import SQLAlchemy.

The checks are functions of an import graph; ``test_the_checks_catch_violations`` feeds them a graph
that breaks every contract, so a checker that passes everything fails the suite.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("service", "pipelines")
DOMAINS = ("trip", "fleet", "drivermodel", "emulator", "can")
COMPOSITIONS = ("pipelines.flows", "pipelines.tripsteps", "pipelines.batch")
#: sibling domain imports that are part of the design
ALLOWED_SIBLINGS = {("drivermodel", "fleet")}
FOREIGN_TO_PIPELINES = ("service", "sqlalchemy", "fastapi", "starlette", "uvicorn", "pydantic")
#: cycles still to remove, owner in the comment (the test fails when one disappears: delete it here)
KNOWN_CYCLES: set[frozenset[str]] = set()
KNOWN_SQL_IN_ENDPOINTS: set[str] = set()
RANK = {"service": 4, "compose": 3, "domain": 2, "core": 1}

Graph = Mapping[str, set[str]]


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def imported_names(path: Path) -> set[str]:
    """Every absolute module name ``path`` imports (``from a import b`` gives ``a.b`` and ``a``)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def import_graph(mods: Mapping[str, Path]) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """(internal module → internal modules it imports, module → external top-level packages it imports)."""

    def resolve(name: str) -> str | None:
        while name:
            if name in mods:
                return name
            name = name.rpartition(".")[0]
        return None

    internal: dict[str, set[str]] = {}
    external: dict[str, set[str]] = {}
    for m, path in mods.items():
        names = imported_names(path)
        internal[m] = {r for n in names if (r := resolve(n)) is not None and r != m}
        external[m] = {n.split(".")[0] for n in names if resolve(n) is None}
    return internal, external


def layer(m: str) -> tuple[str, str | None]:
    """(layer, domain) of module ``m``."""
    if m.split(".")[0] == "service":
        return "service", None
    if m in COMPOSITIONS:
        return "compose", None
    for d in DOMAINS:
        if m == f"pipelines.{d}" or m.startswith(f"pipelines.{d}."):
            return "domain", d
    return "core", None


def layer_violations(graph: Graph) -> list[str]:
    out = []
    for m, targets in graph.items():
        (lm, dm) = layer(m)
        for t in targets:
            (lt, dt) = layer(t)
            if RANK[lt] > RANK[lm]:
                out.append(f"{m} ({lm}) imports {t} ({lt}), a higher layer")
            elif lm == lt == "domain" and dm != dt and (dm, dt) not in ALLOWED_SIBLINGS:
                out.append(f"{m} ({dm}) imports {t} ({dt}): domain packages are independent")
    return sorted(out)


def foreign_imports(external: Mapping[str, set[str]]) -> list[str]:
    return sorted(
        f"{m} imports {x}"
        for m, xs in external.items()
        if m.split(".")[0] == "pipelines"
        for x in xs
        if x in FOREIGN_TO_PIPELINES
    )


def cycles(graph: Graph) -> list[frozenset[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[frozenset[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(frozenset(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def sql_outside_repositories(external: Mapping[str, set[str]], names: Iterable[str]) -> list[str]:
    """CLI commands and endpoints that import SQLAlchemy (queries belong in a domain's repository)."""
    return sorted(
        m
        for m in names
        if (m.startswith("service.cli") or m.endswith(".endpoints")) and "sqlalchemy" in external.get(m, set())
    )


MODULES = modules()
GRAPH, EXTERNAL = import_graph(MODULES)


def test_the_tree_is_seen() -> None:
    assert len(MODULES) > 100
    assert "pipelines.flows" in GRAPH["service.results.service"]
    assert "service.ingest.service" in GRAPH["service.results.repository"]  # a function-level import too
    assert "sqlalchemy" in EXTERNAL["service.db"]


def test_layers() -> None:
    assert layer_violations(GRAPH) == []


def test_pipelines_is_a_plain_library() -> None:
    assert foreign_imports(EXTERNAL) == []


def test_no_import_cycles() -> None:
    found = set(cycles(GRAPH))
    assert found - KNOWN_CYCLES == set(), sorted(sorted(c) for c in found - KNOWN_CYCLES)
    assert KNOWN_CYCLES - found == set(), f"fixed, remove from KNOWN_CYCLES: {KNOWN_CYCLES - found}"


def test_cli_and_endpoints_hold_no_sql() -> None:
    found = set(sql_outside_repositories(EXTERNAL, MODULES))
    assert found - KNOWN_SQL_IN_ENDPOINTS == set()
    assert KNOWN_SQL_IN_ENDPOINTS - found == set(), "fixed, remove from KNOWN_SQL_IN_ENDPOINTS"


def test_the_checks_catch_violations() -> None:
    bad = {
        "pipelines.signals": {"pipelines.trip.mass"},  # core → domain
        "pipelines.trip.mass": {"pipelines.fleet.fuel_map", "pipelines.flows"},  # sibling, compose
        "pipelines.flows": {"service.db"},  # compose → service
        "pipelines.drivermodel.whatif": {"pipelines.fleet.fuel_map"},  # allowed
        "service.a": {"service.b"},
        "service.b": {"service.a"},
    }
    assert layer_violations(bad) == [
        "pipelines.flows (compose) imports service.db (service), a higher layer",
        "pipelines.signals (core) imports pipelines.trip.mass (domain), a higher layer",
        "pipelines.trip.mass (domain) imports pipelines.flows (compose), a higher layer",
        "pipelines.trip.mass (trip) imports pipelines.fleet.fuel_map (fleet): domain packages are independent",
    ]
    assert cycles(bad) == [frozenset({"service.a", "service.b"})]
    assert foreign_imports({"pipelines.x": {"numpy", "sqlalchemy"}, "service.y": {"sqlalchemy"}}) == [
        "pipelines.x imports sqlalchemy"
    ]
    assert sql_outside_repositories(
        {
            "service.cli.x": {"sqlalchemy"},
            "service.a.endpoints": {"sqlalchemy"},
            "service.a.repository": {"sqlalchemy"},
        },
        ["service.cli.x", "service.a.endpoints", "service.a.repository"],
    ) == ["service.a.endpoints", "service.cli.x"]
