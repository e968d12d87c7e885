"""A study's records written for analysis elsewhere (`assist study export`), stripped of
anything identifying: participants by their pseudonymous id and number only, no times of
day (consent, trials and answers carry none), and no free text unless asked for (a person
may write their name in it). Three CSV files, one row per participant, trial and answer."""

from __future__ import annotations

import csv
from pathlib import Path

from study.protocol import FACTOR_LEVELS, Protocol
from study.records import StudyRecords

TRIAL_FIELDS = (
    "participant",
    "number",
    "phase",
    "block",
    "place",
    "practice",
    "seed",
    *FACTOR_LEVELS,
    "target",
    "wrong_goal",
    "outcome",
    "at_goal",
    "success",
    "time_s",
    "ticks",
    "tc",
    "input_integral",
    "demo_id",
)


def export_csv(
    records: StudyRecords, protocol: Protocol, out: Path, free_text: bool = False
) -> dict[str, int]:
    """participants.csv, trials.csv and answers.csv under `out`; how many rows each."""
    out.mkdir(parents=True, exist_ok=True)
    participants = records.participants(protocol.name)
    groups = [f.name for f in protocol.between]
    rows = {"participants": [], "trials": [], "answers": []}
    for p in participants:
        rows["participants"].append(
            {
                "participant": p["id"],
                "number": p["number"],
                "kind": p["kind"],
                **{g: p["group_levels"].get(g) for g in groups},
            }
        )
        for t in records.trials(p["id"]):
            rows["trials"].append(
                {
                    **{k: t.get(k) for k in TRIAL_FIELDS if k not in FACTOR_LEVELS},
                    **{f: t["conditions"].get(f) for f in FACTOR_LEVELS},
                    "number": p["number"],
                }
            )
        for a in records.answers(p["id"]):
            if a["instrument"] == "free_text" and not free_text:
                continue
            answer = a["answer"]
            values = {k: v for k, v in answer.items() if k not in ("modes", "order")}
            for item, value in values.items():
                rows["answers"].append(
                    {
                        "participant": p["id"],
                        "number": p["number"],
                        "phase": a["phase"],
                        "block": a["block"],
                        **{f: a["block_levels"].get(f) for f in FACTOR_LEVELS},
                        "instrument": a["instrument"],
                        "item": item,
                        "value": value,
                        "modes_in_order": " ".join(answer.get("order", [])),
                    }
                )
    fields = {
        "participants": ("participant", "number", "kind", *groups),
        "trials": TRIAL_FIELDS,
        "answers": (
            "participant",
            "number",
            "phase",
            "block",
            *FACTOR_LEVELS,
            "instrument",
            "item",
            "value",
            "modes_in_order",
        ),
    }
    for name, table in rows.items():
        with open(out / f"{name}.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields[name])
            writer.writeheader()
            writer.writerows(table)
    return {name: len(table) for name, table in rows.items()}


def study_demo_ids(records: StudyRecords, protocol: Protocol) -> set[str]:
    """The demo ids of the study's trials: what its LeRobot export holds."""
    return {
        t["demo_id"]
        for p in records.participants(protocol.name)
        for t in records.trials(p["id"])
        if t["demo_id"]
    }
