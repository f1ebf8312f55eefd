import dataclasses
import functools

from fastapi import APIRouter

import core
from app.schemas import HyperparameterPublic, MethodPublic, MethodsPublic

router = APIRouter(tags=["methods"])


def _json_default(value: object) -> object:
    return list(value) if isinstance(value, tuple) else value


@router.get("/methods")
def read_methods() -> MethodsPublic:
    """The training methods, each with its hyperparameters (PPO's, then its own): defaults, types and docs.

    A run's ``config`` takes any of these names, flat: ``{"learning_rate": 1e-3, "num_steps": 1024}``.
    """
    return _methods()


@functools.cache
def _methods() -> MethodsPublic:
    """Built once: the methods are the process's (``core.METHODS``), and every page asks for them."""
    methods = [
        MethodPublic(
            id=spec.id,
            description=spec.description,
            uses_helpers=spec.uses_helpers,
            hyperparameters=[
                HyperparameterPublic(
                    **{**dataclasses.asdict(h), "default": _json_default(h.default)}
                )
                for h in spec.hyperparameters()
            ],
        )
        for spec in core.METHODS.values()
    ]
    return MethodsPublic(data=methods, count=len(methods))
