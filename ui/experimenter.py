"""The experimenter's requests to `assist ui`: set up a participant's session, see who is
alive (what `assist status` shows), and read one participant's stored history (what
`assist models` and `assist feedback` show), all through the services' own queries; and
what `assist eval` scores for them, by running it on the store (it reads SQLite, offline:
no service answers it)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from protocols import keys
from protocols.messages import FEEDBACK_HISTORY, MODEL_HISTORY, STATS
from protocols.schema import ProtocolError
from protocols.ui import (
    ASSIGN,
    EXPERIMENTER_MESSAGES,
    HISTORY,
    SCORES,
    STUDY_ENROL,
    STUDY_PARTICIPANTS,
    checked,
)
from services.bus import alive_services, query

STATS_TIMEOUT_S = 2.0
EVAL_TIMEOUT_S = 300.0  # a user's every demo replayed under every version: seconds, usually


def handle(server, body) -> dict:
    """One request of an experimenter's page; raises ProtocolError for what is refused."""
    schema, message = checked(body, EXPERIMENTER_MESSAGES, "an experimenter")
    if schema is ASSIGN:
        return assign(server, message)
    if schema is HISTORY:
        return history(server.zenoh, keys.check_name("user", message["user"]))
    if schema is SCORES:
        return scores(server.store, keys.check_name("user", message["user"]), message["kind"])
    if schema in (STUDY_ENROL, STUDY_PARTICIPANTS):
        return study(server, enrol=schema is STUDY_ENROL)
    return status(server)


def study(server, enrol: bool) -> dict:
    """The server's study: with `enrol` a new participant first (their id and their page's
    path); its title and every participant with where they are."""
    from study.records import participant_rows

    host = server.study
    if host is None:
        raise ProtocolError(
            "unavailable",
            "no study is loaded: start assist ui --study PROTOCOL, or assist study run",
        )
    out: dict = {"protocol": host.protocol.name, "title": host.protocol.title}
    if enrol:
        pid, number = host.enrol()
        out["enrolled"] = {"participant": pid, "number": number, "path": f"/?user={pid}"}
    out["participants"] = participant_rows(host.records, host.protocol)
    return out


def assign(server, message: dict) -> dict:
    """Keep the participant's next session and tell their open pages."""
    user = keys.check_name("user", message["user"])
    assignment = {k: v for k, v in message.items() if k != "schema" and v is not None}
    server.assignments[user] = assignment
    for page in list(server.pages):
        if page.user == user:
            page.emit("assignment", json.dumps(assignment))
    return {"assigned": assignment, "pages": sum(p.user == user for p in server.pages)}


def status(server) -> dict:
    """The services alive and each one's stats, and the participants' pages open here."""
    alive = alive_services(server.zenoh, timeout=1.0)
    services = {}
    for name, instances in sorted(alive.items()):
        try:
            stats = query(server.zenoh, keys.stats_key(name), b"", STATS, STATS_TIMEOUT_S)
        except ProtocolError as error:
            stats = {"error": error.message}
        services[name] = {"instances": instances, "stats": stats}
    pages = sorted(
        {"user": p.user, "session": p.drive.session if p.drive else None}.items()
        for p in server.pages
        if p.role == "participant"
    )
    return {"services": services, "pages": [dict(p) for p in pages]}


def history(zsession, user: str) -> dict:
    """The user's model versions (goal weights and observer) and feedback reports; what is
    not stored yet comes back empty, not as an error."""
    out: dict = {"user": user}
    lookups = {
        "models": (keys.model_key(user, "history"), MODEL_HISTORY),
        "observer_models": (keys.observer_model_key(user, "history"), MODEL_HISTORY),
        "feedback": (keys.feedback_key(user, "history"), FEEDBACK_HISTORY),
    }
    for name, (key, schema) in lookups.items():
        try:
            reply = query(zsession, key, b"", schema, STATS_TIMEOUT_S)
        except ProtocolError as error:
            if error.code not in ("unknown_user", "unavailable"):
                raise
            out[name] = []
            continue
        out[name] = reply["reports"] if name == "feedback" else reply["models"]
    return out


def scores(store: Path | None, user: str, kind: str) -> dict:
    """`assist eval --user U --kind K` on the server's store, in a process of its own (niced:
    the participants' pages come first), summarised for the page's table and chart."""
    if store is None:
        raise ProtocolError(
            "unavailable",
            "scores are read from the store: start assist ui with --db (assist up --ui "
            "passes its own)",
        )
    with tempfile.TemporaryDirectory(prefix="assist-ui-eval-") as out:
        command = [sys.executable, "-m", "cli", "eval", "--db", str(store), "--user", user]
        command += ["--kind", kind, "--out", out, "--workers", "1", "--no-progress"]
        if shutil.which("nice"):
            command = ["nice", "-n", "10", *command]
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=EVAL_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            raise ProtocolError(
                "unavailable", f"assist eval did not finish in {EVAL_TIMEOUT_S:.0f} s"
            ) from None
        lines = done.stderr.strip().splitlines()
        if done.returncode != 0:  # nothing to score (or no such user): said, not an error
            reason = lines[-1].removeprefix("assist eval: ") if lines else "assist eval failed"
            return {"user": user, "kind": kind, "scored": False, "reason": reason}
        body = json.loads((Path(out) / "latest" / "eval.json").read_text())
    return {"user": user, **summary(body["users"][user], kind)}


def summary(result: dict, kind: str) -> dict:
    """One user's eval.json result as the page shows it: a row per predictor scored, its gain
    over the baseline with the bootstrap interval, accuracy against the fraction of the
    motion seen (where a guess stopped it, for observer models), the recommended version."""
    goal = kind == "goal"
    baseline = "default" if goal else "prior"
    rows = []
    for name, a in result["aggregates"].items():
        n = a["episodes"] if goal else a["guesses"]
        if not n:
            continue
        pair = (name, baseline) if goal else (baseline, name)  # observer: loss below the prior
        gain = next(
            (c for c in result["comparisons"] if (c["a"], c["b"]) == pair and name != baseline),
            None,
        )
        metrics = ("mean_log_p", "accuracy", "settled_at") if goal else ("log_loss", "accuracy")
        rows.append(
            {
                "predictor": name,
                "n": n,
                **{m: a.get(m) for m in metrics},
                "gain": None if gain is None else {k: gain[k] for k in ("mean", "low", "high")},
            }
        )
    curve = "accuracy_by_seen" if goal else "accuracy_by_stop"  # by the motion seen (shown)
    curves = {r["predictor"]: result["aggregates"][r["predictor"]][curve] for r in rows}
    return {
        "kind": kind,
        "scored": True,
        "counts": result["demos"] if goal else result["guesses"],
        "baseline": baseline,
        "rows": rows,
        "curves": curves,
        "recommendation": result["recommendation"],
    }
