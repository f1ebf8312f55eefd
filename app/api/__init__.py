"""The HTTP API under ``/api``: one router per resource; every one but health behind the token check."""

from fastapi import APIRouter, Depends
from fastapi.routing import APIRoute

from app.api.deps import require_token
from app.api.errors import COMMON_RESPONSES, UNAUTHORIZED_RESPONSE
from app.api.routes import (
    checkpoints,
    envs,
    events,
    health,
    helper_rewards,
    helper_weight_map,
    methods,
    presets,
    rollouts,
    runs,
    sweeps,
)

API_PREFIX = "/api"
RESOURCE_ROUTERS = (
    health.router,
    envs.router,
    methods.router,
    presets.router,
    helper_rewards.router,
    runs.router,
    helper_weight_map.router,
    sweeps.router,
    rollouts.router,
    checkpoints.router,
    events.router,
)
"""Every router of the API, in the order they are included (which is the OpenAPI document's order)."""

api_router = APIRouter(prefix=API_PREFIX, responses=COMMON_RESPONSES)
api_router.include_router(health.router)
for _router in RESOURCE_ROUTERS[1:]:
    api_router.include_router(
        _router, dependencies=[Depends(require_token)], responses=UNAUTHORIZED_RESPONSE
    )


def documented_methods() -> dict[str, set[str]]:
    """Each documented path template under /api with the methods it serves, in the document's order.

    Read from the routers rather than from ``app.openapi()``, whose generation takes 0.3-1 s: too long for
    the first 404 or 405 a new app answers (``app.api.errors`` needs this table for its ``Allow`` header).
    """
    table: dict[str, set[str]] = {}
    for router in RESOURCE_ROUTERS:
        for route in router.routes:
            if isinstance(route, APIRoute) and route.include_in_schema:
                table.setdefault(API_PREFIX + route.path_format, set()).update(route.methods or ())
    return table
