"""The study runner's short form in CI: simulated participants through the services, their
records, and the analysis of them."""

import csv
import itertools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from services.export import export_lerobot
from services.store import Store
from study.design import group_of
from study.export import export_csv, study_demo_ids
from study.protocol import parse
from study.records import StudyRecords
from study.report import analysis
from study.simulated import preference, run_simulated

ROOT = Path(__file__).resolve().parents[2]
SMALL = {
    "name": "small",
    "title": "a dry run",
    "consent": "You agree.",
    "factors": {
        "mode": {"levels": ["timid", "aggressive"]},
        "correctness": {"levels": ["right", "wrong"]},
    },
    "defaults": {"difficulty": "hard"},
    "phase": [
        {
            "name": "main",
            "seeds": [11],
            "practice": 1,
            "timeout_s": 30.0,
            "blocks_by": ["correctness"],
            "questionnaire": ["preference", "tlx"],
        }
    ],
}


def test_two_simulated_participants_through_the_services_leave_records_that_analyse(
    zsession, tmp_path
):
    protocol = parse(SMALL)
    with StudyRecords(tmp_path / "study.db") as records:
        ids = run_simulated(zsession, protocol, records, 2, concurrency=2)
        assert [p["number"] for p in records.participants("small")] == [0, 1]
        assert len(set(ids)) == 2 and all(i.startswith("p") for i in ids)
        for pid in ids:
            trials = records.trials(pid)
            assert [t["practice"] for t in trials] == [1, 0, 0, 0, 0]
            for t in trials:
                assert t["demo_id"] and t["ticks"] > 0 and len(t["p_target"]) == t["ticks"]
                wrong = t["conditions"]["correctness"] == "wrong" and not t["practice"]
                assert (t["wrong_goal"] is not None) == wrong
                if wrong:  # the robot was made wrong at the start, and right by the end
                    assert t["wrong_goal"] != t["target"] and t["p_target"][0] < 0.1
            answers = records.answers(pid)
            assert [a["instrument"] for a in answers] == ["preference", "preference"]
            assert {a["block_levels"]["correctness"] for a in answers} == {"right", "wrong"}
        summary = analysis(records, protocol)
    cells = summary["cells"]["hard"]
    for correctness in ("right", "wrong"):
        for mode in ("timid", "aggressive"):
            cell = cells[correctness][mode]
            assert cell["n"] == 2 and cell["time_s"] > 0 and 0 <= cell["success_rate"] <= 1
        shares = [cells[correctness][m]["preference_share"] for m in ("timid", "aggressive")]
        assert sum(shares) == pytest.approx(1.0)
    model = summary["tests"]["mixed_model"]
    assert "C(mode)" in model["model"] and model["participants"] == 2
    assert set(summary["fig3"]["wrong"]) == {"timid", "aggressive"}


def test_a_simulated_preference_is_for_the_faster_mode_and_says_how_strongly():
    answer = preference({"timid": [6.0, 7.0], "aggressive": [4.0, 4.5]})
    assert answer == {"modes": ["aggressive", "timid"], "preferred": "aggressive", "strength": 3}
    assert preference({"a": [5.0], "b": [5.5]})["strength"] == 1
    assert preference({"a": [5.0], "b": [5.0]})["preferred"] is None


@pytest.mark.slow
def test_assist_study_analyze_simulated_prints_the_cells_and_writes_the_figure(tmp_path):
    protocol = tmp_path / "small.toml"
    protocol.write_text(
        "\n".join(
            [
                'name = "small"',
                'title = "a dry run"',
                'consent = "You agree."',
                "[factors.mode]",
                'levels = ["timid", "aggressive"]',
                "[[phase]]",
                'name = "main"',
                "seeds = [11]",
                'questionnaire = ["preference"]',
            ]
        )
    )
    command = ["study", "analyze", str(protocol), "--simulated", "2", "--json", "--no-progress"]
    result = subprocess.run(
        [sys.executable, "-m", "cli", *command, "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    cell = summary["cells"]["easy"]["right"]["timid"]
    assert set(cell) >= {"time_s", "success_rate", "preference_share", "n"}
    assert summary["simulated"] == 2 and summary["elapsed_s"] > 0
    for plot in ("fig2", "fig3"):
        assert Path(summary["plots"][plot]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "terms" in summary["tests"]["mixed_model"]


def assist(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "cli", "study", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )


def test_check_and_plan_say_what_a_protocol_holds(tmp_path):
    checked = assist("check", "examples/fig2.toml", "--json")
    assert checked.returncode == 0, checked.stderr
    summary = json.loads(checked.stdout)
    assert (summary["blocks"], summary["trials"], summary["practice_trials"]) == (4, 26, 2)
    plan = assist("plan", "examples/training.toml", "--participant", "1")
    assert plan.returncode == 0 and "feedback=off" in plan.stdout and "then: tlx" in plan.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\ntitle = "t"\nconsent = "c"\n[factors.speed]\nlevels = [1, 2]\n')
    refused = assist("check", str(bad))
    assert refused.returncode == 2 and "factors.speed: unknown factor" in refused.stderr


LEGIBILITY = {
    "name": "tiny-legibility",
    "title": "a dry run of a legibility study",
    "consent": "You agree.",
    "factors": {"motion": {"levels": ["predictable", "legible"]}},
    "phase": [
        {"name": "learn", "task": "guess", "factors": [], "seeds": [0], "queries": 3},
        {"name": "test", "task": "probe", "seeds": [7]},
    ],
}


def test_a_legibility_study_learns_from_the_guesses_and_probes_with_the_model(zsession, tmp_path):
    """Guesses teach the learner; each probe is a motion to the trial's target, the legible
    one made for the observer model the guesses made; the records hold the answer and its
    time, and the analysis gives P(correct) along the motion per motion."""
    protocol = parse(LEGIBILITY)
    with StudyRecords(tmp_path / "study.db") as records:
        ids = run_simulated(zsession, protocol, records, 2, concurrency=2)
        kinds = [p["kind"] for p in records.participants("tiny-legibility")]
        assert kinds == ["inverse_planning", "heading"]  # observers outside the model first
        for pid in ids:
            learn, *probes = records.trials(pid)
            assert (learn["task"], learn["answers"], learn["observer_version"]) == ("guess", 3, 3)
            assert [t["task"] for t in probes] == ["probe", "probe"]
            assert {t["conditions"]["motion"] for t in probes} == {"predictable", "legible"}
            assert probes[0]["target"] != probes[1]["target"]  # one scene, two objects
            for t in probes:
                assert t["observer_version"] == 3 and 0 <= t["time_s"] <= t["duration_s"]
                assert t["success"] == (t["at_goal"] == t["target"])
                assert t["outcome"] == ("not_sure" if t["at_goal"] is None else "answered")
        summary = analysis(records, protocol)
    assert "cells" not in summary and summary["trials"] == 6
    assert summary["guesses"]["answers_per_participant"] == 3
    figures = summary["legibility"]
    assert figures["fraction"][0] == 0 and figures["fraction"][-1] == 1
    for motion in ("predictable", "legible"):
        curve = figures["p_correct"][motion]["curve"]
        assert curve[0] == 0 and all(b >= a for a, b in itertools.pairwise(curve))
        assert figures["p_correct"][motion]["n"] == 2
    assert figures["paired_at_0_4"]["n"] == 2
    assert "C(motion)" in figures["mixed_model"]["model"]


TRAINING = {
    "name": "tiny-training",
    "title": "a dry run of a training study",
    "consent": "You agree.",
    "factors": {"feedback": {"levels": ["on", "off"], "assignment": "between"}},
    "defaults": {"mode": "none"},
    "phase": [
        {"name": "pre", "factors": [], "seeds": [201], "set": {"feedback": "off"}},
        {"name": "train", "factors": [], "seeds": [301, 302]},
        {"name": "post", "factors": [], "seeds": [201], "set": {"feedback": "off"}},
    ],
}


def test_a_training_study_gets_t_c_on_every_trial_from_the_reports(zsession, tmp_path):
    protocol = parse(TRAINING)
    with StudyRecords(tmp_path / "study.db") as records:
        ids = run_simulated(zsession, protocol, records, 2, concurrency=2)
        kinds = [p["kind"] for p in records.participants("tiny-training")]
        assert kinds == ["learning-axis", "learning-axis"]  # the next two: detour, one each
        groups = [p["group_levels"] for p in records.participants("tiny-training")]
        assert groups == [{"feedback": "on"}, {"feedback": "off"}]
        for pid in ids:
            trials = records.trials(pid)
            assert [t["phase"] for t in trials] == ["pre", "train", "train", "post"]
            closed_at_goal = [t for t in trials if t["at_goal"] is not None]
            assert closed_at_goal and all(0 <= t["tc"] <= 1 for t in closed_at_goal)
        summary = analysis(records, protocol)
        counts = export_csv(records, protocol, tmp_path / "export")
        demo_ids = study_demo_ids(records, protocol)
    assert counts == {"participants": 2, "trials": 8, "answers": 0}
    with open(tmp_path / "export" / "trials.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["feedback"] for r in rows} == {"on", "off"} and all(r["target"] for r in rows)
    assert "consented_at" not in rows[0] and "recorded_at" not in rows[0]  # no times of day
    for _ in range(100):  # the goal-learner stores each demo as it comes
        with Store(os.environ["ASSIST_DB"]) as store:
            done = export_lerobot(store, tmp_path / "lerobot", demo_ids=demo_ids)
        if done.episodes == len(demo_ids):
            break
        time.sleep(0.1)
    assert done.episodes == len(demo_ids) == 8
    status = assist("status", "examples/training.toml", "--records", str(tmp_path / "study.db"))
    assert status.returncode == 0  # of another protocol's name: no participants of it
    assert "no participants yet" in status.stdout
    assert summary["participants_per_arm"] == {"with": 1, "without": 1}
    assert set(summary["probe_tc"]["pre"]) == {"with", "without"}
    assert summary["reduction_diff_ci_low"] is None  # under 3 participants an arm


def test_the_training_figures_pair_each_participants_pre_and_post_test():
    from study.analyze import training_figures

    protocol = parse(TRAINING)
    participants = [
        {"id": f"p{i}", "group_levels": {"feedback": "on" if i < 3 else "off"}} for i in range(6)
    ]
    trials = []
    for i in range(6):
        pre, post = 0.4, (0.2 if i < 3 else 0.36)  # with: halves; without: -10%
        trials += [
            {"participant": f"p{i}", "phase": "pre", "tc": pre},
            {"participant": f"p{i}", "phase": "post", "tc": post},
            {"participant": f"p{i}", "phase": "train", "tc": 0.9},  # not a probe
        ]
    figures = training_figures(trials, participants, protocol)
    assert figures["probe_tc"]["pre"] == {"with": pytest.approx(0.4), "without": pytest.approx(0.4)}
    assert figures["reduction"]["with"] == pytest.approx(0.5)
    assert figures["reduction"]["without"] == pytest.approx(0.1)
    assert figures["reduction_diff"] == pytest.approx(0.4)
    assert figures["reduction_diff_ci_low"] == pytest.approx(0.4)  # no spread to resample
    assert training_figures(trials, participants, parse(SMALL)) is None  # not a training study


def test_each_between_subject_group_gets_every_kind_of_simulated_participant():
    from study.simulated import _Person

    protocol = parse(TRAINING)
    kinds = [_Person.kind(protocol, k) for k in range(4)]
    groups = [group_of(protocol, k)["feedback"] for k in range(4)]
    assert sorted(zip(groups, kinds, strict=True)) == [
        ("off", "learning-axis"),
        ("off", "learning-detour"),
        ("on", "learning-axis"),
        ("on", "learning-detour"),
    ]


def test_assist_study_run_enrols_serves_the_page_and_stops_on_ctrl_c(services, tmp_path):
    """The documented command against running services: a participant enrolled, their page
    served, the records where it says; Ctrl-C ends it cleanly; status lists them."""
    import signal
    import urllib.request

    flags = [arg for endpoint in services.client_endpoints() for arg in ("-e", endpoint)]
    records = tmp_path / "fig2.db"
    command = ["study", "run", "examples/fig2.toml", "--records", str(records), "--port", "0"]
    run = subprocess.Popen(
        [sys.executable, "-m", "cli", *command, *flags],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        # as from a terminal: a suite started in the background inherits SIGINT ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        enrolled = run.stdout.readline()
        assert enrolled.startswith("enrolled participant p"), enrolled + run.stderr.read()
        pid = enrolled.split()[2]
        served = run.stdout.readline()
        assert f"participant {pid}: http://127.0.0.1:" in served and str(records) in served
        url = served.split()[3]
        with urllib.request.urlopen(url, timeout=10) as page:
            assert page.status == 200 and b"participant.js" in page.read()
    finally:
        run.send_signal(signal.SIGINT)
        _, stderr = run.communicate(timeout=30)
    assert run.returncode == 0 and "Traceback" not in stderr
    status = assist("status", "examples/fig2.toml", "--records", str(records), "--json")
    (row,) = json.loads(status.stdout)["participants"]
    assert row["participant"] == pid and row["step"] == "consent" and row["of"] == 26
