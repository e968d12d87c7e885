"""The assist service's outbox: pending demos until acknowledged, journals of running
episodes that survive the service, one service per file."""

import subprocess
import sys
from array import array

import pytest

from services.outbox import Outbox, OutboxLocked, journal_bytes

WIDTHS = {"time": 1, "position": 3}


def test_a_demo_stays_pending_until_delivered_and_survives_a_reopen(tmp_path):
    path = tmp_path / "outbox.db"
    with_outbox = Outbox(path)
    with_outbox.put("d1", "ann", "s1", 0, b'{"x": 1}')
    with_outbox.put("d2", "ann", "s1", 1, b'{"x": 2}')
    with_outbox.failed("d1", "unavailable: no answer")
    with_outbox.close()
    reopened = Outbox(path)
    pending = reopened.pending()
    assert [p["demo_id"] for p in pending] == ["d1", "d2"]
    assert pending[0]["payload"] == b'{"x": 1}' and pending[0]["attempts"] == 1
    reopened.delivered("d1")
    reopened.failed("d2", "wrong_schema: bad", refused=True)
    assert reopened.pending() == []
    assert reopened.counts() == {"pending": 0, "refused": 1, "journalled": 0}
    reopened.close()


def test_a_running_episode_is_recovered_from_its_journal_as_far_as_it_was_written(tmp_path):
    path = tmp_path / "outbox.db"
    columns = {"time": array("d"), "position": array("d")}
    for tick in range(7):
        columns["time"].append(tick * 0.01)
        columns["position"].extend([tick, tick + 0.5, -tick])
    outbox = Outbox(path)
    outbox.journal("d9", {"demo_id": "d9", "episode": 3}, WIDTHS)
    outbox.journal_rows("d9", 0, 4, journal_bytes(columns, WIDTHS, 0, 4))
    outbox.journal_rows("d9", 4, 3, journal_bytes(columns, WIDTHS, 4, 7))
    outbox.close()  # as if the service died here

    reopened = Outbox(path)
    [(header, recovered)] = reopened.cut_short()
    assert header == {"demo_id": "d9", "episode": 3}
    assert recovered["time"] == [t * 0.01 for t in range(7)]
    assert recovered["position"][5] == [5.0, 5.5, -5.0]
    reopened.put("d9", "ann", "s1", 3, b"{}")  # the demo made of it replaces the journal
    assert reopened.cut_short() == []
    reopened.close()


def test_a_second_service_on_one_outbox_is_refused_with_the_holder(tmp_path):
    path = tmp_path / "outbox.db"
    first = Outbox(path)
    other = subprocess.run(
        [sys.executable, "-c", f"from services.outbox import Outbox; Outbox({str(path)!r})"],
        capture_output=True,
        text=True,
    )
    assert other.returncode != 0 and "in use by pid" in other.stderr
    with pytest.raises(OutboxLocked):
        Outbox(path)  # another opener in this process too
    first.close()
    Outbox(path).close()  # free again
