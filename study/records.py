"""A study's records (SQLite, one file per study run): its participants by pseudonymous id,
every trial with its conditions, target and outcome, and every questionnaire answer with
the block's conditions. No names or other identifying information are asked for or kept:
a participant is a random id the runner makes, and the number that orders their schedule.
"""

from __future__ import annotations

import json
import secrets
import sqlite3
import threading
from datetime import UTC, datetime
from pathlib import Path

from sqlite_utils import Database


def timestamp() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def shared_levels(block) -> dict[str, str]:
    """The levels every (non-practice) trial of a block had: its own factors', the
    between-subject ones, the phase's held ones and the defaults."""
    trials = [t for t in block.trials if not t.practice] or list(block.trials)
    first = trials[0].conditions
    return {k: v for k, v in first.items() if all(t.conditions[k] == v for t in trials)}


class StudyRecords:
    """The records of one study run, in `path` (made with its tables if new)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        # one connection for the runner's threads (each participant's), writes one at a time
        self.db = Database(sqlite3.connect(self.path, check_same_thread=False))
        self.db.execute("PRAGMA journal_mode=WAL")
        self.lock = threading.Lock()
        if "participants" not in self.db.table_names():
            self._create()

    def _create(self) -> None:
        self.db["participants"].create(
            {
                "id": str,
                "protocol": str,
                "number": int,
                "kind": str,  # "person", or the simulated user's strategy
                "group_levels": str,  # JSON: the between-subject levels
                "consented_at": str,
            },
            pk="id",
            not_null={"protocol", "number", "kind"},
        )
        self.db["participants"].create_index(["protocol", "number"], unique=True)
        self.db["trials"].create(
            {
                "id": int,
                "participant": str,
                "phase": str,
                "block": int,
                "place": int,  # its place in the participant's schedule
                "practice": int,
                "seed": int,
                "conditions": str,  # JSON: every factor's level
                "target": int,
                "wrong_goal": int,  # the robot's, in a robot-wrong trial; null otherwise
                "session": str,
                "demo_id": str,
                "outcome": str,  # closed, ended (the time-out), or no_input
                "at_goal": int,
                "success": int,
                "time_s": float,
                "ticks": int,
                "p_target": str,  # JSON: P(target) at each tick, as the robot acted on it
                "predicted": str,  # JSON: the predicted goal at each tick
                "input_integral": float,
                "tc": float,  # t_c under the default weights (the report's), training studies
                "task": str,  # teleop, guess or probe (the phase's)
                "answers": int,  # a guess trial's: the snippets answered
                "duration_s": float,  # a probe's: the motion's length (time_s: the press)
                "observer_version": int,  # the observer model a guess trial made, a probe's
                # legible motion was made for (null: none yet, the prior)
                "recorded_at": str,
            },
            pk="id",
            foreign_keys=[("participant", "participants", "id")],
        )
        self.db["trials"].create_index(["participant", "place"], unique=True)
        self.db["answers"].create(
            {
                "id": int,
                "participant": str,
                "phase": str,
                "block": int,
                "block_levels": str,  # JSON: the levels every trial of the block had
                "instrument": str,
                "answer": str,  # JSON
                "answered_at": str,
            },
            pk="id",
            foreign_keys=[("participant", "participants", "id")],
        )

    def next_number(self, protocol: str) -> int:
        """The number the next participant of `protocol` gets."""
        row = self.db.execute(
            "SELECT COALESCE(MAX(number) + 1, 0) FROM participants WHERE protocol = ?",
            [protocol],
        ).fetchone()
        return int(row[0])

    def enrol(
        self, protocol: str, kind: str, group: dict, consented: bool = True
    ) -> tuple[str, int]:
        """A new participant: a pseudonymous id, and their number (the next in this study);
        a person consents on their page (`consent`), a simulated one at once."""
        with self.lock, self.db.conn:
            number = self.next_number(protocol)
            pid = "p" + secrets.token_hex(4)
            self.db["participants"].insert(
                {
                    "id": pid,
                    "protocol": protocol,
                    "number": number,
                    "kind": kind,
                    "group_levels": json.dumps(group),
                    "consented_at": timestamp() if consented else None,
                }
            )
        return pid, number

    def add_trial(self, row: dict) -> None:
        fields = {**row, "recorded_at": timestamp()}
        for name in ("conditions", "p_target", "predicted"):
            fields[name] = json.dumps(fields[name])
        fields["practice"], fields["success"] = int(row["practice"]), int(row["success"])
        with self.lock, self.db.conn:
            self.db["trials"].insert(fields, alter=True)  # records from before `task` too

    def add_answer(self, participant: str, block, instrument: str, answer) -> None:
        row = {
            "participant": participant,
            "phase": block.phase,
            "block": block.index,
            "block_levels": json.dumps(shared_levels(block)),
            "instrument": instrument,
            "answer": json.dumps(answer),
            "answered_at": timestamp(),
        }
        with self.lock, self.db.conn:
            self.db["answers"].insert(row)

    def consent(self, participant: str) -> None:
        with self.lock, self.db.conn:
            self.db["participants"].update(participant, {"consented_at": timestamp()})

    def participant(self, participant: str) -> dict | None:
        rows = list(self.db["participants"].rows_where("id = ?", [participant]))
        return {**rows[0], "group_levels": json.loads(rows[0]["group_levels"])} if rows else None

    def participants(self, protocol: str) -> list[dict]:
        rows = self.db["participants"].rows_where("protocol = ?", [protocol], order_by="number")
        return [{**r, "group_levels": json.loads(r["group_levels"])} for r in rows]

    def trials(self, participant: str) -> list[dict]:
        rows = self.db["trials"].rows_where("participant = ?", [participant], order_by="place")
        return [
            {**r, **{k: json.loads(r[k]) for k in ("conditions", "p_target", "predicted")}}
            for r in rows
        ]

    def answers(self, participant: str) -> list[dict]:
        rows = self.db["answers"].rows_where("participant = ?", [participant], order_by="id")
        return [
            {**r, "block_levels": json.loads(r["block_levels"]), "answer": json.loads(r["answer"])}
            for r in rows
        ]

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> StudyRecords:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def participant_rows(records: StudyRecords, protocol) -> list[dict]:
    """Each participant of `protocol` and where they are: trials done of their schedule,
    answers given, their step (consent, trials or done)."""
    from study.design import schedule

    rows = []
    for p in records.participants(protocol.name):
        done = len(records.trials(p["id"]))
        total = sum(len(b.trials) for b in schedule(protocol, p["number"]))
        step = "consent" if p["consented_at"] is None else ("done" if done == total else "trials")
        rows.append(
            {
                "participant": p["id"],
                "number": p["number"],
                "kind": p["kind"],
                "group": p["group_levels"],
                "consented": p["consented_at"] is not None,
                "trials": done,
                "of": total,
                "answers": len(records.answers(p["id"])),
                "step": step,
            }
        )
    return rows
