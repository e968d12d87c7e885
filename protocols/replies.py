"""Replies built from what a service keeps, the same for every service that answers them:
a model query's reply is assist.model/1 or assist.model.history/1, whichever service
(goal-learner, legibility) keeps the kind."""

from __future__ import annotations

from typing import Protocol

from protocols.messages import MODEL, MODEL_HISTORY


class ModelVersions(Protocol):
    """Where a user's model versions are read (services/store.py `Store`)."""

    def model(self, user: str, kind: str) -> dict: ...

    def history(self, user: str, kind: str) -> list[dict]: ...


def model_reply(models: ModelVersions, user: str, kind: str, what: str) -> bytes:
    """The reply of `<user>/model/current|history` (and `.../observer/...`): the user's
    current version of `kind` (assist.model/1) or all of them (assist.model.history/1).
    What `models` raises for a user with none goes through (the service says `unknown_user`)."""
    if what == "current":
        return MODEL.dump(**models.model(user, kind))
    return MODEL_HISTORY.dump(user=user, models=models.history(user, kind))
