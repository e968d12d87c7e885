"""Offline evaluation of stored models (`assist eval`): read the SQLite store, replay what
each user did through each model version and baseline, and score it. No Zenoh, no services.
Goal models are evaluated in services/eval_goal.py (each demo replayed, in worker processes),
observer models in services/eval_observer.py (each guess), with what both share in
services/eval_common.py.

The result is one JSON-ready dict whose numbers are rounded and whose order is fixed, so the
same store gives the same bytes (bootstrap seeds derive from the seed and the names
compared, not from the order of the work).
"""

from __future__ import annotations

import contextlib
import itertools
import math

from services.eval_common import EvalError, EvalOptions
from services.eval_goal import close_readers, goal_plan, goal_result, score_tasks
from services.eval_observer import evaluate_observer
from services.store import Store, StoreError

SCHEMA = "assist.eval/1"
DIGITS = 6


def _round(value):
    """Numbers rounded (NaN as None), recursively: stable bytes and valid JSON."""
    if isinstance(value, dict):
        return {k: _round(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_round(v) for v in value]
    if isinstance(value, bool | int | str) or value is None:
        return value
    value = float(value)
    return None if not math.isfinite(value) else round(value, DIGITS)


def evaluate(
    store: Store,
    users: list[str] | None,
    options: EvalOptions,
    progress=None,
    workers: int = 1,
    batched: bool = True,
) -> dict:
    """Every user's evaluation (or those named), as one JSON-ready, rounded dict; `workers`
    processes replay the demos (the result does not depend on how many); `progress(n)` is
    called as demos (or guesses) are done. `batched` False: each goal predictor a live
    GoalPredictor of its own (the same beliefs, to rounding: what `assist bench eval` times
    batching against)."""
    known = store.users()
    if users is None:
        users = known
    for user in users:
        if user not in known:
            raise EvalError(f"no user {user!r} in the store")
    body = {
        "schema": SCHEMA,
        "kind": options.kind,
        "split": options.split,
        "baselines": list(options.baseline_names),
        "seed": options.seed,
        "stride": options.stride,
        "users": {},
    }
    with contextlib.ExitStack() as stack:
        pool = None
        if workers > 1 and options.kind == "goal" and str(store.path) != ":memory:":
            from concurrent.futures import ProcessPoolExecutor

            from sim.workers import quiet_on_interrupt

            pool = stack.enter_context(
                ProcessPoolExecutor(max_workers=workers, initializer=quiet_on_interrupt)
            )
        stack.callback(close_readers)
        try:
            if options.kind == "goal":  # every user's demos in one stream of work
                plans = {user: goal_plan(store, user, options) for user in users}
                if progress is not None:  # the demos nothing replays count as done
                    progress(sum(len(p["demos"]) - len(p["tasks"]) for p in plans.values()))
                tasks = [t for p in plans.values() for t in p["tasks"]]
                scored = iter(score_tasks(tasks, pool, progress, batched))
                for user, plan in plans.items():
                    mine = list(itertools.islice(scored, len(plan["tasks"])))
                    body["users"][user] = goal_result(plan, options, mine)
            else:
                for user in users:
                    body["users"][user] = evaluate_observer(store, user, options, progress)
        except StoreError as exc:
            raise EvalError(str(exc)) from None
    return _round(body)


def work_of(store: Store, users: list[str] | None, kind: str) -> int:
    """How many demos (or guesses) an evaluation will replay: for its progress bar."""
    table = "demos" if kind == "goal" else "guesses"
    users = store.users() if users is None else users
    return sum(store.db[table].count_where("user = ?", [u]) for u in users)
