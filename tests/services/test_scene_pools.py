"""A scene's query pool built by a child process into its file, then loaded from it; a file
that cannot be read built again; a build that fails said so (services/scene_pools.py)."""

import subprocess

import numpy as np
import pytest

from learners.legibility.cue_bank import bank_features
from learners.motion.limits import LimitError, check_motion, playable_times, played_samples
from services import scene_pools
from services.scene_pools import PLAY_HZ, built_in_a_process, load, pool_file, save
from sim.panda import REST_POSTURE, panda_limits


def _same(one, other) -> None:
    assert [q.describe() for q in one.pool] == [q.describe() for q in other.pool]
    for a, b in zip(one.pool, other.pool, strict=True):
        assert a.stop_index == b.stop_index and np.array_equal(a.features, b.features)
        assert np.array_equal(one.play(a).joints, other.play(b).joints)
    assert np.array_equal(one.start_joints, other.start_joints)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pools")
    return folder, built_in_a_process(0, folder)


def test_a_pool_is_built_by_a_child_process_then_loaded_from_its_file(built, monkeypatch):
    folder, pool = built
    assert pool_file(folder, 0).is_file()
    # the cues of each query are those of the motion as the arm plays it, as built
    for query in pool.pool[::37]:
        shown = bank_features(pool.layout, pool.play(query).snippet)[query.stop_index]
        assert np.array_equal(query.features, shown)

    def no_build(*args, **kwargs):
        raise AssertionError("built again")

    monkeypatch.setattr(subprocess, "run", no_build)
    _same(pool, built_in_a_process(0, folder))


def test_an_unreadable_file_is_built_again_and_a_failed_build_says_why(
    built, tmp_path, monkeypatch
):
    _, pool = built
    path = pool_file(tmp_path, 0)
    path.write_bytes(b"not a pool")

    def child(command, **kwargs):
        save(pool, path)  # what the child writes
        return subprocess.CompletedProcess(command, 0, "", "")

    monkeypatch.setattr(subprocess, "run", child)
    _same(pool, built_in_a_process(0, tmp_path))

    def failing(command, **kwargs):
        return subprocess.CompletedProcess(command, 1, "", "Traceback ...\nValueError: boom\n")

    monkeypatch.setattr(subprocess, "run", failing)
    with pytest.raises(RuntimeError, match=r"exit 1.*boom"):
        built_in_a_process(5, tmp_path)


def test_a_pool_file_names_the_code_that_made_it(tmp_path, monkeypatch):
    before = pool_file(tmp_path, 3)
    monkeypatch.setattr(scene_pools, "code_digest", lambda: "other-code")
    assert pool_file(tmp_path, 3) != before


def test_the_file_round_trips_with_no_pickles(built, tmp_path):
    _, pool = built
    path = tmp_path / "again.npz"
    save(pool, path)
    _same(pool, load(path))
    with np.load(path, allow_pickle=False) as stored:
        assert all(stored[name].dtype != object for name in stored.files)


def test_every_motion_of_the_pool_plays_within_the_arms_limits(built):
    """As the snippet player commands it (its rate, from and to rest), every motion kept in
    the pool passes the datasheet's limits; the ones that could not are left out, loudly."""
    _, pool = built
    limits = panda_limits()
    for motion in pool.played.values():
        times, joints = played_samples(motion.snippet.times, motion.joints, limits, PLAY_HZ)
        check_motion(times, joints, limits, "a pool's motion")
    assert len(pool.pool) > 100  # most of it is kept


def test_a_motion_that_jumps_is_refused_and_one_that_starts_fast_is_eased():
    limits = panda_limits()
    times = np.linspace(0.0, 2.0, 21)
    joints = np.tile(REST_POSTURE, (21, 1))
    joints[:, 0] = np.linspace(0.0, 1.0, 21)  # 0.5 rad/s from the first sample on
    eased = playable_times(times, joints, limits, PLAY_HZ)
    check_motion(*played_samples(eased, joints, limits, PLAY_HZ), limits, "eased")
    assert eased[-1] > times[-1] and np.allclose(np.diff(eased)[1:-1], 0.1)  # only its ends
    joints[11:, 4] += 1.5  # joint 5 turns 1.5 rad in 0.1 s
    with pytest.raises(LimitError, match="joint 5"):
        playable_times(times, joints, limits, PLAY_HZ)
