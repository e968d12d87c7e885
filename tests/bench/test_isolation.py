"""`assist bench isolation` in a short form: under the secure profile bob reaches nothing of
alice's, and her own session completes; the keys the issue names are printed."""

import argparse

import pytest

from bench import isolation


@pytest.mark.slow
def test_under_the_secure_profile_nothing_crosses_between_users():
    figures = isolation.main(argparse.Namespace(rounds=1, open=False))
    assert figures["attempts"] > 30
    assert figures["cross_user_accepted"] == 0 and figures["cross_user_delivered"] == 0
    assert figures["wrong_password_refused"] and figures["unknown_user_refused"]
    assert figures["own_session_ok"]
