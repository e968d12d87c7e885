"""What the store's writers share: which errors under the worker end it."""

from __future__ import annotations

import sqlite3

import pytest

from services.store_worker import StoreFailed, _store_failing_as_fatal


def _raising(error: Exception):
    def take(*args):
        raise error

    return take


def test_the_store_failing_ends_the_worker_but_a_write_the_rows_refuse_does_not():
    with pytest.raises(StoreFailed, match="disk I/O error"):
        _store_failing_as_fatal(_raising(sqlite3.OperationalError("disk I/O error")))
    with pytest.raises(StoreFailed):
        _store_failing_as_fatal(_raising(sqlite3.DatabaseError("file is not a database")))
    with pytest.raises(sqlite3.IntegrityError):  # the message's doing: refused, not fatal
        _store_failing_as_fatal(_raising(sqlite3.IntegrityError("UNIQUE constraint failed")))
    assert _store_failing_as_fatal(lambda a, b: a + b, 1, 2) == 3
