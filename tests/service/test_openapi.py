"""The OpenAPI document names a response schema for every route (issue 20), so client generators get types.

Every operation's success response carries content with a schema: JSON bodies a named component
(``$ref``, or an array of one), files (PNG, SVG, CSV, HTML, text) a string schema. Every route the app
serves is in the document (except the dashboard's trailing-slash redirect and the docs pages themselves).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from service.access import iter_routes

NOT_DOCUMENTED = {
    ("GET", "/dashboard/"),  # a redirect to /dashboard
    ("GET", "/openapi.json"),
    ("GET", "/docs"),
    ("GET", "/docs/oauth2-redirect"),
    ("GET", "/redoc"),
}


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, dict[str, Any]]:
    from service.app import create_app
    from service.settings import Settings

    db = Path(tmp_path_factory.mktemp("openapi")) / "unused.db"
    app = create_app(Settings(database_url=f"sqlite:///{db}", log_json=False))
    return app, app.openapi()


def _named(schema: dict[str, Any]) -> bool:
    if "$ref" in schema:
        return True
    if schema.get("type") == "array":
        return _named(schema.get("items", {}))
    return False


def test_every_route_is_documented(api: tuple[Any, dict[str, Any]]) -> None:
    app, doc = api
    documented = {(m.upper(), p) for p, ops in doc["paths"].items() for m in ops}
    served = set(iter_routes(app))
    assert served - NOT_DOCUMENTED == documented


def test_every_operation_names_its_response_schema(api: tuple[Any, dict[str, Any]]) -> None:
    _app, doc = api
    problems = []
    n = 0
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            ok = {code: r for code, r in op["responses"].items() if code.startswith("2")}
            if not ok:
                problems.append(f"{method.upper()} {path}: no success response")
            for code, r in ok.items():
                content = r.get("content") or {}
                if not content:
                    problems.append(f"{method.upper()} {path} {code}: no content")
                for media, body in content.items():
                    n += 1
                    schema = body.get("schema") or {}
                    if media == "application/json":
                        if not _named(schema):
                            problems.append(f"{method.upper()} {path} {code}: JSON without a named schema: {schema}")
                    elif schema.get("type") != "string":
                        problems.append(f"{method.upper()} {path} {code} {media}: no string schema: {schema}")
    assert n >= 50
    assert problems == [], "\n".join(problems)


def test_named_schemas_document_their_fields(api: tuple[Any, dict[str, Any]]) -> None:
    """No response component is an empty object: each lists its properties."""
    _app, doc = api
    empty = [
        name
        for name, s in doc["components"]["schemas"].items()
        if s.get("type") == "object" and not s.get("properties") and "enum" not in s
    ]
    assert empty == []
