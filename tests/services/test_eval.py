"""assist eval on small stores made by hand: which version scores which demo, the figures
against a direct replay, rejected demos apart, observer guesses, --apply, an old store, and
the errors."""

import json
import warnings
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest
from sqlite_utils import Database

from cli import main
from learners.base.scene import Scene
from learners.intent.evaluation import MIN_EPISODES, mean_log_p
from learners.intent.features import DEFAULT_WEIGHTS, FEATURE_NAMES
from learners.intent.prediction import GoalPredictor
from learners.legibility.committee import Committee
from learners.legibility.observer_belief import answer_observations, user_seed
from protocols.messages import GOAL_WEIGHTS
from services.demo_columns import encode_columns
from services.eval_common import EvalError, EvalOptions
from services.eval_goal import LEARNED, SERVED
from services.eval_report import (
    REPORT_HTML,
    eval_text,
    project_commit,
    table,
    write,
    write_run,
)
from services.eval_results import NO_INTERVAL
from services.evaluate import evaluate, work_of
from services.migrations import migrations
from services.store import Store
from sim.scenes import make_scene

DT = 0.01
AXIS = [0.1, 1.0, 1.0, 1.0, 0.0, 0.0, 2.0]  # one axis at a time: what these demos do
SEEDS = (3, 4, 5, 6, 10, 12, 14, 16)  # easy scenes whose axis reach the axis weights read
CONTEXT = {"store": "s.db", "date": "2026-12-18T23:15:00", "commit": "abc1234"}


def axis_demo(user: str, k: int, weight: float = 1.0) -> dict:
    """A reach along x, then y, then z to a goal's pregrasp, then straight in: an axis user."""
    rng = np.random.default_rng(k)
    scene = make_scene(SEEDS[k % len(SEEDS)], "easy", 3)
    goal = k % len(scene.objects)
    grasp = scene.goal_set().goals[goal].grasps[0]
    here, corner, corners = scene.start_position.copy(), scene.start_position.copy(), []
    for axis in range(3):
        corner = corner.copy()
        corner[axis] = grasp.pregrasp[axis]
        corners.append(corner)
    positions, twists = [], []
    for corner in [*corners, grasp.position]:
        leg = corner - here
        steps = max(1, round(float(np.linalg.norm(leg)) / (0.2 * DT)))
        velocity = leg / (steps * DT)
        for _ in range(steps):
            positions.append(here.copy())
            twists.append(np.concatenate([velocity + rng.normal(0, 0.01, 3), np.zeros(3)]))
            here = here + velocity * DT
    ticks = len(positions)
    goals = len(scene.objects)
    return {
        "demo_id": f"{user}-{k}",
        "user": user,
        "session": "s",
        "episode": k,
        "outcome": "closed",
        "at_goal": goal,
        "ticks": ticks,
        "dt": DT,
        "arbitration": "timid",
        "clock": "sim",
        "goals": [o.name for o in scene.objects],
        "scene": scene.to_dict(),
        "model_version": None,
        "time": (np.arange(ticks) * DT).tolist(),
        "position": positions,
        "orientation": np.tile(scene.start_orientation, (ticks, 1)).tolist(),
        "user_twist": twists,
        "command_twist": twists,
        "posterior": np.full((ticks, goals), 1 / goals).tolist(),
        "alpha": np.zeros(ticks).tolist(),
        "_weight": weight,
    }


def store_of(path, demos: int, versions: dict[int, list[float]], user: str = "ann", rejected=()):
    """`demos` axis demos; after demo k (0-based) the version of weights versions[k]."""
    with Store(path) as store:
        for k in range(demos):
            demo = axis_demo(user, k)
            demo.pop("_weight")
            weight = 0.0 if k in rejected else 1.0
            row, _ = store.add_demo(demo, weight=weight, reason="bent" if weight == 0 else "")
            if k in versions:
                params = {"weights": versions[k], "features": list(FEATURE_NAMES)}
                store.save_model(user, GOAL_WEIGHTS, params, {"demos": k + 1}, learned_from=row)
    return path


def test_prequential_a_version_scores_only_the_demos_after_the_one_it_learned_from(tmp_path):
    path = store_of(tmp_path / "a.db", 6, {1: AXIS, 3: DEFAULT_WEIGHTS.tolist()})
    with Store(path) as store:
        body = evaluate(store, None, EvalOptions(stride=1))
    rows = body["users"]["ann"]["episodes"]
    assert [sorted(k for k in r["scores"] if k.startswith("v")) for r in rows] == [
        [],
        [],
        ["v1"],
        ["v1"],
        ["v1", "v2"],
        ["v1", "v2"],
    ]
    assert [r["learned_version"] for r in rows] == [None, None, 1, 1, 2, 2]
    assert all(set(r["scores"]) >= {"default", "straight", "uniform", "nearest"} for r in rows)
    assert [LEARNED in r["scores"] for r in rows] == [False, False, True, True, True, True]
    # the default's figures are the live predictor's on the user's input, tick for tick
    with Store(path) as store:
        demo = store.demos("ann")[2]
    scene = Scene.from_dict(demo["scene"])
    predictor = GoalPredictor(scene.goal_set(), DEFAULT_WEIGHTS, obstacles=scene.obstacles)
    belief = np.array(
        [
            predictor.update(p, q, np.array(u[:3]), np.array(u[3:]), DT).copy()
            for p, q, u in zip(
                demo["position"], demo["orientation"], demo["user_twist"], strict=True
            )
        ]
    )
    assert rows[2]["scores"]["default"]["mean_log_p"] == pytest.approx(
        mean_log_p(belief, demo["at_goal"]), abs=1e-6
    )
    uniform = rows[2]["scores"]["uniform"]
    assert uniform["mean_log_p"] == pytest.approx(np.log(1 / 3), abs=1e-6)
    aggregates = body["users"]["ann"]["aggregates"]
    assert aggregates["default"]["episodes"] == 6 and aggregates["v2"]["episodes"] == 2
    assert len(aggregates["v1"]["accuracy_by_seen"]) == 10
    # effort: the user's input, straight along each leg at 0.2 m/s (plus noise), is the way
    effort = body["users"]["ann"]["effort"]
    assert list(effort) == ["timid"] and effort["timid"]["demos"] == 6
    speeds = np.linalg.norm(np.array(demo["user_twist"])[:, :3], axis=1)
    assert rows[2]["effort"]["input_integral"] == pytest.approx(speeds.sum() * DT, rel=1e-6)
    assert rows[2]["effort"]["robot_share"] == 0.0 and rows[2]["effort"]["idle_s"] == 0.0
    assert rows[2]["effort"]["disagreement_rad"] == pytest.approx(0.0, abs=1e-6)


def test_holdout_scores_the_last_demos_with_the_versions_made_before_them(tmp_path):
    path = store_of(tmp_path / "h.db", 10, {1: AXIS, 8: AXIS})
    done = []
    with Store(path) as store:
        body = evaluate(store, ["ann"], EvalOptions(split="holdout:0.2"), done.append)
        assert sum(done) == work_of(store, ["ann"], "goal") == 10  # the bar ends full
    result = body["users"]["ann"]
    assert result["versions"] == [1]  # v2 learned from a held-out demo
    assert [r["demo"] for r in result["episodes"]] == [9, 10]
    assert all("v1" in r["scores"] for r in result["episodes"])


def test_rejected_demos_are_scored_in_columns_of_their_own_and_the_same_bytes(tmp_path):
    """Which demos are rejected depends on what was served: every predictor is scored on
    them too, apart (eval.json, the table, the page), so none is favoured by leaving them out."""
    path = store_of(tmp_path / "r.db", 8, {0: AXIS}, rejected=(2, 5, 6))
    with Store(path) as store:
        one = evaluate(store, None, EvalOptions(), workers=1)
        two = evaluate(store, None, EvalOptions(), workers=2)
    result = one["users"]["ann"]
    assert result["demos"]["rejected"] == 3 and result["demos"]["scored"] == 5
    assert result["rejected"][SERVED]["episodes"] == result["rejected"]["v1"]["episodes"] == 3
    assert result["aggregates"]["default"]["episodes"] == 5
    apart = {(c["a"], c["b"]): c for c in result["rejected_comparisons"]}
    assert {(c["a"], c["b"]) for c in result["comparisons"]} == set(apart)
    assert apart[("v1", SERVED)]["episodes"] == 3 and apart[("v1", SERVED)]["low"] is not None
    rejected = [r for r in result["episodes"] if r["rejected"]]
    gain = np.mean(
        [r["scores"]["v1"]["mean_log_p"] - r["scores"][SERVED]["mean_log_p"] for r in rejected]
    )
    assert apart[("v1", SERVED)]["mean"] == pytest.approx(gain, abs=1e-6)
    assert eval_text(one) == eval_text(two)
    json.loads(eval_text(one))  # valid JSON: no NaN
    lines = table(one)
    assert "rej n" in lines[1] and "rej gain over served" in lines[1]
    v1 = next(line for line in lines if line.strip().startswith("v1 "))
    assert f" {result['rejected']['v1']['mean_log_p']:.3f} " in v1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        write(one, tmp_path / "out", CONTEXT)
    page = (tmp_path / "out" / REPORT_HTML).read_text()
    assert "<th>rejected log P</th>" in page and "<dt>rejected" in page


def test_a_user_whose_demos_were_all_rejected_still_gets_their_rows(tmp_path):
    path = store_of(tmp_path / "all.db", 3, {}, rejected=(0, 1, 2))
    with Store(path) as store:
        body = evaluate(store, None, EvalOptions())
    lines = table(body)
    row = next(line for line in lines if line.strip().startswith("default "))
    assert row.split()[1] == "0" and row.split()[2] == "-"  # none kept; three rejected
    assert f"{body['users']['ann']['rejected']['default']['mean_log_p']:.3f}" in row


def test_the_unbatched_evaluation_is_the_batched_one(tmp_path):
    """What `assist bench eval` times batching against gives the same scores: each (demo,
    predictor) through a live GoalPredictor of its own, at the same stride."""
    path = store_of(tmp_path / "b.db", 5, {0: AXIS, 2: DEFAULT_WEIGHTS.tolist()}, rejected=(3,))
    with Store(path) as store:
        batched = evaluate(store, None, EvalOptions(), workers=1)
        unbatched = evaluate(store, None, EvalOptions(), workers=2, batched=False)
    for a, b in zip(
        batched["users"]["ann"]["episodes"], unbatched["users"]["ann"]["episodes"], strict=True
    ):
        assert a["scores"].keys() == b["scores"].keys()
        for name, scores in a["scores"].items():  # (accuracy's credit for an exact tie at the
            for key in ("mean_log_p", "brier"):  # top flips on a rounding difference)
                assert scores[key] == pytest.approx(b["scores"][name][key], abs=2e-6)


def test_a_user_with_no_demos_and_one_version_evaluates_to_nothing_to_recommend(tmp_path):
    with Store(tmp_path / "e.db") as store:
        store.save_model("bo", GOAL_WEIGHTS, {"weights": AXIS}, {})
        body = evaluate(store, None, EvalOptions())
    result = body["users"]["bo"]
    assert result["versions"] == [1] and result["episodes"] == []
    assert result["aggregates"]["v1"] == {"episodes": 0}
    assert result["recommendation"]["version"] is None


def test_unknown_users_versions_baselines_and_splits_are_refused(tmp_path):
    path = store_of(tmp_path / "u.db", 2, {0: AXIS})
    with Store(path) as store:
        with pytest.raises(EvalError, match="no user"):
            evaluate(store, ["nobody"], EvalOptions())
        with pytest.raises(EvalError, match="version 7"):
            evaluate(store, None, EvalOptions(versions=(7,)))
    for bad in ({"split": "holdout:1.5"}, {"split": "random"}, {"baselines": ("oracle",)}):
        with pytest.raises(EvalError):
            EvalOptions(**bad)


def test_observer_versions_score_the_guesses_after_them(tmp_path):
    rng = np.random.default_rng(2)
    with Store(tmp_path / "o.db") as store:
        parent = None
        for index in range(5):
            features = rng.uniform(0, 1, (3, 8))  # the cue bank's, at three goals
            guess = {
                "user": "cy",
                "session": "g",
                "query_index": index,
                "query": {"goal": 0, "stop": 0.2 * index + 0.1},
                "features": features.tolist(),
                "answer": int(features[:, 0].argmax()),
                "confidence": 0.8,
                "pressed_at": None,
            }
            parent = store.add_guess(guess, {"parent": parent}, {})
        body = evaluate(store, None, EvalOptions(kind="observer"))
        guesses = store.guesses("cy")
    rows = body["users"]["cy"]["episodes"]
    assert [sorted(k for k in r["scores"] if k.startswith("v")) for r in rows][:3] == [
        [],
        ["v1"],
        ["v1", "v2"],
    ]
    belief = Committee.from_prior(user_seed("cy"))
    belief.update(answer_observations(guesses[0]["features"], guesses[0]["answer"]))
    expected = -np.log(belief.predictive(np.array(guesses[1]["features"]))[guesses[1]["answer"]])
    assert rows[1]["scores"]["v1"]["log_loss"] == pytest.approx(expected, abs=1e-5)
    assert rows[0]["scores"]["uniform"]["log_loss"] == pytest.approx(np.log(4), abs=1e-6)
    assert body["users"]["cy"]["aggregates"]["prior"]["guesses"] == 5
    lines = table(body)
    assert lines[1].split()[:2] == ["predictor", "n"] and lines[2].split()[:2] == ["prior", "5"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        written = {p.name for p in write(body, tmp_path / "out", CONTEXT)}
    assert {"accuracy-cy.png", "loglik-cy.png"} <= written
    page = (tmp_path / "out" / REPORT_HTML).read_text()
    assert "<dt>log-loss" in page and "log-loss below prior" in page


def test_an_old_store_upgrades_and_its_records_link_to_each_other(tmp_path):
    path = tmp_path / "old.db"
    db = Database(path)
    migrations.apply(db, stop_before="m009_record_links")  # the schema before the links
    db["users"].insert({"name": "ann", "created_at": "t0"})
    db["sessions"].insert({"user": "ann", "session": "s", "started_at": "t1", "seed": 0})
    for k in range(3):
        demo = axis_demo("ann", k)
        demo.pop("_weight")
        shapes, data = encode_columns(demo)
        row = {key: demo[key] for key in ("demo_id", "user", "session", "episode", "outcome")}
        row.update(at_goal=demo["at_goal"], ticks=demo["ticks"], dt=DT, arbitration="timid")
        row.update(clock="sim", goals=json.dumps(demo["goals"]), shapes=json.dumps(shapes))
        row.update(data=data, created_at=f"t{2 + 2 * k}", scene=json.dumps(demo["scene"]))
        db["demos"].insert(row)
    for version in (1, 2):  # made right after demos 1 and 2 (t3, t5)
        db["models"].insert(
            {
                "user": "ann",
                "kind": GOAL_WEIGHTS,
                "version": version,
                "params": json.dumps({"weights": AXIS}),
                "metrics": "{}",
                "created_at": f"t{1 + 2 * version}",
            }
        )
    db.close()
    with Store(path) as store:
        assert "m009_record_links" in [m.name for m in migrations.applied(store.db)]
        assert [m["learned_from"] for m in store.history("ann", GOAL_WEIGHTS)] == [1, 2]
        assert [d["session_started_at"] for d in store.demos("ann")] == ["t1"] * 3
        assert store.db["sessions"].pks == ["user", "session", "started_at"]
        body = evaluate(store, None, EvalOptions())
    rows = body["users"]["ann"]["episodes"]
    assert [r["learned_version"] for r in rows] == [None, 1, 2]


def test_the_command_writes_its_files_applies_its_recommendation_and_refuses_nonsense(
    tmp_path, capsys
):
    # v1 reads these axis reaches; v2 (the default weights again) is current and does not
    path = store_of(tmp_path / "c.db", MIN_EPISODES + 3, {0: AXIS, 1: DEFAULT_WEIGHTS.tolist()})
    out = tmp_path / "eval"
    args = ["eval", "--db", str(path), "--out", str(out), "--no-progress", "--workers", "1"]
    assert main([*args, "--apply"]) == 0
    printed = capsys.readouterr().out
    assert (
        "recommended: v1 (current: v2)" in printed and "goal-weights v1 is current now" in printed
    )
    with Store(path) as store:
        assert store.model("ann", GOAL_WEIGHTS)["version"] == 1
    first_run = (out / "latest").resolve()
    assert f"wrote {first_run}" in printed and f"{out / 'latest'} points at it" in printed
    names = {p.name for p in first_run.iterdir()}
    assert {"eval.json", "curves.csv", "report.html", "accuracy-ann.png", "loglik-ann.png"} <= names
    first = (first_run / "eval.json").read_bytes()
    assert main([*args, "--user", "ann"]) == 0
    second_run = (out / "latest").resolve()
    assert second_run != first_run and second_run.parent == out.resolve()
    second = json.loads((second_run / "eval.json").read_text())
    assert second["users"]["ann"]["recommendation"]["current"] == 1
    assert first != (second_run / "eval.json").read_bytes()  # the current version changed
    capsys.readouterr()
    (tmp_path / "notes.txt").write_text("not a store")
    for bad, message in (
        (["--db", str(tmp_path / "none.db")], "does not exist"),
        (["--db", str(tmp_path / "notes.txt")], "cannot open"),
        (["--user", "nobody"], "no user"),
        (["--versions", "9"], "version 9"),
        (["--split", "holdout:2"], "split"),
        (["--baselines", "oracle"], "baseline"),
    ):
        assert main([*args, *bad]) == 1
        assert message in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [first_run.name, second_run.name, "latest"]
    )


def served_store(path):
    """ann's demos 0-5: v1 (after demo 0) serves the default weights along routes, v2 (after
    demo 2) its learned weights; each demo made under the version current then."""
    served = {0: "default_routes", 2: "learned"}
    with Store(path) as store:
        version = None
        for k in range(6):
            demo = axis_demo("ann", k)
            demo.pop("_weight")
            demo["model_version"] = version
            row, _ = store.add_demo(demo)
            if k in served:
                params = {"weights": AXIS, "features": list(FEATURE_NAMES), "served": served[k]}
                version = store.save_model("ann", GOAL_WEIGHTS, params, {}, learned_from=row)
    return path


def test_each_demo_is_scored_under_what_its_user_was_served_and_compared_with_it(tmp_path):
    with Store(served_store(tmp_path / "s.db")) as store:
        lost = axis_demo("ann", 6)  # made under a version the store does not have
        lost.pop("_weight")
        store.add_demo({**lost, "model_version": 9})
        body = evaluate(store, None, EvalOptions(baselines=("uniform",)))  # served: no baseline
    result = body["users"]["ann"]
    rows = result["episodes"]
    assert [r["served"] for r in rows] == ["straight", "default", "default", "v2", "v2", "v2", None]
    assert SERVED not in rows[-1]["scores"]
    rows = rows[:-1]
    for row in rows:
        assert "default" not in row["scores"] and "straight" not in row["scores"]
    assert rows[3]["scores"][SERVED] == rows[3]["scores"]["v2"]
    assert rows[0]["scores"][SERVED]["mean_log_p"] != rows[1]["scores"][SERVED]["mean_log_p"]
    assert result["aggregates"][SERVED]["episodes"] == 6
    over_served = [c for c in result["comparisons"] if c["b"] == SERVED]
    assert [c["a"] for c in over_served] == ["v1", "v2", LEARNED]
    v2 = next(c for c in over_served if c["a"] == "v2")
    assert v2["episodes"] == 3 and v2["mean"] == 0.0  # v2 was what they got
    table_text = "\n".join(table(body))
    assert "gain over served" in table_text


def test_no_interval_from_fewer_than_three_demos_in_the_json_the_table_or_the_page(tmp_path):
    path = store_of(tmp_path / "n.db", 4, {0: AXIS, 1: AXIS})  # v2 scores demos 3 and 4 only
    with Store(path) as store:
        body = evaluate(store, None, EvalOptions())
    comparisons = body["users"]["ann"]["comparisons"]
    few = next(c for c in comparisons if (c["a"], c["b"]) == ("v2", "default"))
    assert few["episodes"] == 2 and few["mean"] is not None
    assert few["low"] is None and few["high"] is None
    enough = next(c for c in comparisons if (c["a"], c["b"]) == ("v1", "default"))
    assert enough["episodes"] == 3 and enough["low"] is not None
    row = next(line for line in table(body) if line.strip().startswith("v2 "))
    assert f"({NO_INTERVAL})" in row and "[" not in row
    context = {"store": str(path), "date": "2026-12-18T23:15:00", "commit": "abc1234"}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # matplotlib's warnings too: none may leak
        written = write(body, tmp_path / "out", context)
    page = (tmp_path / "out" / REPORT_HTML).read_text()
    assert "n=2, no interval: n&lt;3" in page and "<h2>Legend</h2>" in page
    for heading in ("<h3>Summary</h3>", "<h3>Comparisons</h3>", "<h3>Plots</h3>"):
        assert heading in page
    for term in ("t_c", "ECE", "Brier", "log P", "served", "learned", "prequential", "holdout"):
        assert f"<dt>{term}" in page
    assert str(path) in page and "abc1234" in page and "2026-12-18T23:15:00" in page
    assert {p.name for p in written} >= {"accuracy-ann.png", "loglik-ann.png"}
    assert all(f"src='{p.name}'" in page for p in written if p.suffix == ".png")


def test_a_user_with_nothing_scored_is_one_line_and_no_plot(tmp_path):
    path = store_of(tmp_path / "m.db", 4, {})  # ann: demos, no versions
    with Store(path) as store:
        store.save_model("bo", GOAL_WEIGHTS, {"weights": AXIS}, {})  # bo: a version, no demos
        body = evaluate(store, None, EvalOptions())
    lines = table(body)
    assert "bo: no demos to score (0 stored)" in lines
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        written = {p.name for p in write(body, tmp_path / "out", CONTEXT)}
    assert "accuracy-ann.png" in written  # the baselines and what was served
    assert "loglik-ann.png" not in written  # no version: no gain to plot
    assert not any("bo" in name for name in written)
    assert "bo: no demos to score (0 stored)." in (tmp_path / "out" / REPORT_HTML).read_text()


def test_observer_eval_of_a_store_without_guesses_says_so_and_writes_nothing(tmp_path, capsys):
    path = store_of(tmp_path / "g.db", 2, {0: AXIS})
    out = tmp_path / "eval"
    args = ["eval", "--db", str(path), "--out", str(out), "--no-progress", "--kind", "observer"]
    assert main(args) == 1
    captured = capsys.readouterr()
    assert captured.err == f"assist eval: no observer guesses in {path}\n"
    assert captured.out == "" and not out.exists()
    assert main([*args, "--user", "ann"]) == 1
    assert f"no observer guesses of 'ann' in {path}" in capsys.readouterr().err
    empty = tmp_path / "empty.db"
    Store(empty).close()
    assert main(["eval", "--db", str(empty), "--out", str(out), "--no-progress"]) == 1
    assert f"no demos to score in {empty}" in capsys.readouterr().err


def test_an_interrupted_run_leaves_latest_where_it_was_and_no_half_written_folder(
    tmp_path, monkeypatch
):
    path = store_of(tmp_path / "i.db", 3, {0: AXIS})
    with Store(path) as store:
        body = evaluate(store, None, EvalOptions())
    base = tmp_path / "eval"
    done = write_run(body, base, CONTEXT, now=datetime(2026, 12, 18, 23, 15))
    again = write_run(body, base, CONTEXT, now=datetime(2026, 12, 18, 23, 15))
    assert (done.name, again.name) == ("20261218-231500", "20261218-231500-2")
    assert (base / "latest").resolve() == again.resolve()

    def interrupted(*_):
        raise KeyboardInterrupt

    monkeypatch.setattr("services.eval_report._plot", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_run(body, base, CONTEXT, now=datetime(2026, 12, 19, 8, 0))
    assert sorted(p.name for p in base.iterdir()) == [done.name, again.name, "latest"]
    assert (base / "latest").resolve() == again.resolve()


def test_the_commit_is_read_from_the_project_else_unknown(monkeypatch):
    assert project_commit() != ""
    monkeypatch.setattr("services.eval_report.ROOT", Path("/"))
    assert project_commit() == "unknown"


@pytest.mark.parametrize("times", [[0.0, 0.5, 1.0], []])
def test_the_feedback_strip_says_its_axis_and_names_only_what_is_drawn(
    tmp_path, monkeypatch, times
):
    import matplotlib.pyplot as plt

    from cli.feedback import plot

    shown = []
    monkeypatch.setattr(plt, "close", shown.append)  # keep the figure to read it
    report = {
        "live": {"settled_at": 0.4},
        "reference": {"settled_at": 0.6},
        "strip": {"times": times, "p_true": [0.3, 0.6, 0.9][: len(times)]},
        "goal_name": "mug",
        "tip_kind": "clear",
    }
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "No artists with labels" from an empty strip
        plot([report], "ann", tmp_path / "f.png")
    history, strip = shown[0].axes
    assert strip.get_xlabel() == "time in the episode (s)"
    assert (strip.get_legend() is not None) == bool(times)
    assert history.get_legend() is not None
