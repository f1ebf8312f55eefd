"""The OpenAPI document as client generators and fuzzers read it: plain operationIds, the auth really in force."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.routing import APIRoute

TOKEN_MODE_NOTE = {
    True: "This service has a token: every /api request except GET /api/health needs "
    "`Authorization: Bearer <token>` (or `?token=` for EventSource).",
    False: "This service has no token (it listens on loopback only): no request needs one.",
}


def operation_id(route: APIRoute) -> str:
    """The route function's name (``create_run``, ``read_runs``): unique across the API, stable, readable."""
    return route.name


def without_auth(schema: dict[str, Any]) -> dict[str, Any]:
    """``schema`` with no security requirement and no 401 answer: what a service without a token does."""
    for operations in schema.get("paths", {}).values():
        for operation in operations.values():
            operation.pop("security", None)
            operation.get("responses", {}).pop("401", None)
    schema.get("components", {}).pop("securitySchemes", None)
    return schema


def install_openapi(app: FastAPI, *, token_required: bool) -> None:
    """Make ``app.openapi()`` say which auth mode runs: without a token, no route declares a scheme."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = build()
            schema["info"]["description"] += "\n\n" + TOKEN_MODE_NOTE[token_required]
            app.openapi_schema = schema if token_required else without_auth(schema)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]  # FastAPI's documented override


def created_response(what: str) -> dict[int | str, dict[str, Any]]:
    """The 201 entry of a route that creates ``what``: its ``Location`` header."""
    return {
        201: {
            "description": f"The {what} was created.",
            "headers": {
                "Location": {
                    "description": f"Path of the new {what}.",
                    "schema": {"type": "string"},
                }
            },
        }
    }
