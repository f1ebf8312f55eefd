"""The HTTP API under ``/api``: one router per resource; every one but health behind the token check."""

from fastapi import APIRouter, Depends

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

api_router = APIRouter(prefix="/api", responses=COMMON_RESPONSES)
api_router.include_router(health.router)
for _router in (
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
):
    api_router.include_router(
        _router, dependencies=[Depends(require_token)], responses=UNAUTHORIZED_RESPONSE
    )
