"""Error answers the OpenAPI document promises: typed bodies, ``Allow`` on 405, refused runs and store
limits as 422."""

from __future__ import annotations

import logging
import re
from collections.abc import Iterable, Mapping
from typing import Any

from fastapi import FastAPI, Request, status
from fastapi.exception_handlers import http_exception_handler, request_validation_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from sqlalchemy.exc import DataError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.run_config import RunValidationError
from app.schemas import ErrorMessage, ValidationErrorBody

logger = logging.getLogger(__name__)

COMMON_RESPONSES: dict[int | str, dict[str, Any]] = {
    status.HTTP_400_BAD_REQUEST: {
        "model": ErrorMessage,
        "description": "The body could not be read as JSON (for example, it is not UTF-8).",
    },
    status.HTTP_422_UNPROCESSABLE_CONTENT: {
        "model": ValidationErrorBody,
        "description": "Nothing was done: ``detail`` lists every problem, each with ``loc``, ``msg`` "
        "and ``type``.",
    },
}
"""Documented on every /api route: FastAPI answers these before a route runs."""

UNAUTHORIZED_RESPONSE: dict[int | str, dict[str, Any]] = {
    status.HTTP_401_UNAUTHORIZED: {
        "model": ErrorMessage,
        "description": "No token, or the wrong one (only when the service has a token).",
    }
}


def path_methods(
    documented: Mapping[str, Iterable[str]],
) -> list[tuple[re.Pattern[str], list[str]]]:
    """Each documented path template as a pattern (a ``{parameter}`` is one path segment) with its methods.

    The first template a path matches wins, as the templates come (``/api/runs/estimate`` before
    ``/api/runs/{run_id}``)."""
    table = []
    for template, methods in documented.items():
        pattern = re.sub(r"\\{[^}]+\\}", "[^/]+", re.escape(template))
        table.append((re.compile(f"^{pattern}$"), sorted(method.upper() for method in methods)))
    return table


def install_error_handlers(app: FastAPI, documented: Mapping[str, Iterable[str]]) -> None:
    """The app's error answers; ``documented`` is each API path template with its methods (for 405s)."""
    methods_by_path = path_methods(documented)

    def allowed_methods(path: str) -> list[str]:
        """The methods the OpenAPI document declares for ``path`` (none for a path it does not know)."""
        return next((methods for pattern, methods in methods_by_path if pattern.match(path)), [])

    @app.exception_handler(RunValidationError)
    async def _run_refused(_request: Request, error: RunValidationError) -> JSONResponse:
        # A run (or a sweep's runs) refused by app.run_config: every problem in FastAPI's own 422 shape.
        return JSONResponse(
            status_code=status.HTTP_422_UNPROCESSABLE_CONTENT, content={"detail": error.errors}
        )

    @app.exception_handler(DataError)
    async def _value_out_of_range(_request: Request, error: DataError) -> JSONResponse:
        # A value the database cannot hold (an id beyond PostgreSQL's 32-bit integers, a NUL in text):
        # the request's fault, and nothing was stored (the transaction rolled back).
        logger.info("refused a value the run store cannot hold: %s", error.orig)
        return JSONResponse(
            status_code=status.HTTP_422_UNPROCESSABLE_CONTENT,
            content={"detail": "a value in the request is out of range for the run store"},
        )

    def method_not_allowed(request: Request) -> JSONResponse | None:
        """A 405 naming every method the path serves, if it does not serve the request's."""
        allowed = allowed_methods(request.url.path)
        if not allowed or request.method in allowed:
            return None
        return JSONResponse(
            {"detail": "Method Not Allowed"},
            status_code=status.HTTP_405_METHOD_NOT_ALLOWED,
            headers={"Allow": ", ".join(allowed)},
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, error: StarletteHTTPException) -> Response:
        # An API path asked with a method it does not serve is a 405, also where the dashboard's catch-all
        # static mount would have answered 404.
        if error.status_code in (status.HTTP_404_NOT_FOUND, status.HTTP_405_METHOD_NOT_ALLOWED):
            refused = method_not_allowed(request)
            if refused is not None:
                return refused
        return await http_exception_handler(request, error)

    @app.exception_handler(RequestValidationError)
    async def _invalid_request(request: Request, error: RequestValidationError) -> Response:
        # PATCH /api/runs/estimate reaches PATCH /api/runs/{run_id}, whose run_id "estimate" is no
        # integer: a 405 for the path it names, not a 422 for a path it does not.
        return method_not_allowed(request) or await request_validation_exception_handler(
            request, error
        )
