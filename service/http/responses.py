"""Answers the dashboard asks for every second, serialised once.

FastAPI validates a returned object against the route's ``response_model`` a second time before it
serialises it. For the hot read endpoints the object is already that model, built from the database by
the view; ``model_json`` hands back its JSON directly (the route keeps ``response_model`` for the OpenAPI
description). About half the CPU of such a request.
"""

from __future__ import annotations

from collections.abc import Sequence

from fastapi import Response
from pydantic import BaseModel, TypeAdapter


def model_json(model: BaseModel, status_code: int = 200) -> Response:
    return Response(content=model.model_dump_json(), media_type="application/json", status_code=status_code)


def models_json(models: Sequence[BaseModel], adapter: TypeAdapter) -> Response:  # type: ignore[type-arg]
    return Response(content=adapter.dump_json(list(models)), media_type="application/json")
