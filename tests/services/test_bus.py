"""The wire helpers: an error reply that is not a service's (Zenoh's own "Timeout") is
`unavailable`, not a malformed message."""

from __future__ import annotations

import pytest

from protocols.messages import SESSION_STARTED
from protocols.schema import ProtocolError
from services.bus import query


def test_an_error_reply_that_is_not_json_is_unavailable_not_malformed(zsession):
    queryable = zsession.declare_queryable(
        "test/bus/zenoh-error", lambda q: q.reply_err(b"Timeout")
    )
    try:
        with pytest.raises(ProtocolError) as info:
            query(zsession, "test/bus/zenoh-error", b"{}", SESSION_STARTED, timeout=5.0)
    finally:
        queryable.undeclare()
    assert info.value.code == "unavailable"
    assert "Timeout" in str(info.value)
