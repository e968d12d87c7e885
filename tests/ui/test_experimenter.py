"""The experimenter's scores: what `assist eval` scores for one user, from the server's store,
in the page's terms; said plainly where there is nothing to score or no store."""

from __future__ import annotations

import asyncio

from aiohttp.test_utils import TestClient, TestServer

from services.eval_common import EvalOptions
from services.evaluate import evaluate
from services.store import Store
from tests.services.test_eval import AXIS, store_of
from tests.ui.test_page import _event, _next, _request
from ui.experimenter import scores
from ui.server import UiServer


def test_the_scores_are_assist_evals_for_that_user_row_by_row(tmp_path):
    path = store_of(tmp_path / "s.db", 6, {1: AXIS})
    got = scores(path, "ann", "goal")
    with Store(path) as store:
        direct = evaluate(store, ["ann"], EvalOptions(kind="goal"))["users"]["ann"]
    assert got["scored"] and got["counts"] == direct["demos"]
    rows = {r["predictor"]: r for r in got["rows"]}
    assert {"default", "uniform", "v1"} <= rows.keys()
    for name, row in rows.items():
        assert row["mean_log_p"] == direct["aggregates"][name]["mean_log_p"]
        assert row["n"] == direct["aggregates"][name]["episodes"]
    assert rows["default"]["gain"] is None  # the baseline is not compared with itself
    assert rows["v1"]["gain"]["mean"] is not None
    assert len(got["curves"]["v1"]) == len(direct["aggregates"]["v1"]["accuracy_by_seen"])
    assert got["recommendation"] == direct["recommendation"]


def test_nothing_to_score_is_said_not_refused(tmp_path):
    path = store_of(tmp_path / "s.db", 2, {})
    nobody = scores(path, "bob", "goal")
    assert not nobody["scored"] and "no user 'bob'" in nobody["reason"]
    unguessed = scores(path, "ann", "observer")
    assert not unguessed["scored"] and "no observer guesses" in unguessed["reason"]


def test_the_page_is_told_when_the_server_has_no_store_and_gets_scores_when_it_has(
    zsession, tmp_path
):
    path = store_of(tmp_path / "s.db", 4, {1: AXIS})

    async def main():
        for store, request in ((None, {"user": "ann"}), (path, {"user": "ann", "kind": "goal"})):
            server = UiServer(zsession, store)
            async with TestServer(server.app) as http, TestClient(http) as client:
                ws = await client.ws_connect("/ws")
                await ws.send_str('{"schema":"ui.hello/1","role":"experimenter"}')
                await _next(ws, _event("welcome"))
                reply = await _request(ws, 1, {"schema": "ui.scores/1", **request})
                if store is None:
                    assert not reply["ok"] and reply["body"]["code"] == "unavailable"
                    assert "--db" in reply["body"]["message"]
                else:
                    assert reply["ok"] and reply["body"]["scored"]
                    assert reply["body"]["user"] == "ann"
                bad = await _request(ws, 2, {"schema": "ui.scores/1", "user": "a/../b"})
                assert bad["body"]["code"] == "bad_key"
                kind = await _request(ws, 3, {"schema": "ui.scores/1", "user": "a", "kind": "x"})
                assert kind["body"]["code"] == "out_of_range"

    asyncio.run(main())
