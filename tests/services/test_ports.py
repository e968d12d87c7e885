import socket

import pytest

from services import ports
from services.ports import ephemeral_range, reserve_ports


def test_leases_lie_outside_the_ephemeral_range_and_never_overlap():
    low, high = ephemeral_range()
    leases = [reserve_ports(4) for _ in range(6)]
    try:
        taken = [p for lease in leases for p in lease.ports]
        assert len(set(taken)) == len(taken)
        assert all(not low <= p <= high for p in taken)
        assert all(ports.LOWEST <= p < 65536 for p in taken)
    finally:
        for lease in leases:
            lease.release()


def test_a_held_block_is_skipped_and_free_again_once_released(monkeypatch):
    first = reserve_ports(2)
    base = first.base
    others = ports.candidate_bases  # any block next: the one after may be another run's
    monkeypatch.setattr(ports, "candidate_bases", lambda: [base, *others()])
    second = reserve_ports(2)
    assert second.base != base  # the lock on the first block held
    first.release()
    second.release()
    with reserve_ports(2) as third:
        assert third.base == base


def test_a_block_where_another_program_listens_is_skipped(monkeypatch):
    with reserve_ports(1) as lease:
        base = lease.base
    with socket.socket() as other:
        other.bind(("127.0.0.1", base + 1))
        other.listen()
        monkeypatch.setattr(ports, "candidate_bases", lambda: [base, base + ports.BLOCK])
        with reserve_ports(3) as lease:
            assert lease.base == base + ports.BLOCK


def test_no_block_left_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(ports, "candidate_bases", lambda: [])
    with pytest.raises(RuntimeError, match="no free block of 2 loopback ports"):
        reserve_ports(2)
    with pytest.raises(ValueError, match="reserve 1 to 16 ports"):
        reserve_ports(17)
