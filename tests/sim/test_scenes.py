import numpy as np
import pytest

from sim.scenes import make_scene


@pytest.mark.parametrize("difficulty", ["easy", "hard"])
def test_scenes_are_seeded_and_change_between_sessions(difficulty):
    a, b, c = make_scene(3, difficulty), make_scene(3, difficulty), make_scene(4, difficulty)
    assert [o.box.center.tolist() for o in a.objects] == [o.box.center.tolist() for o in b.objects]
    assert [o.box.center.tolist() for o in a.objects] != [o.box.center.tolist() for o in c.objects]
    assert 3 <= len(a.objects) <= 8
    assert all(o.grasps for o in a.objects)


def test_easy_is_spread_with_top_grasps_hard_is_close_with_a_wall():
    for seed in range(10):
        easy, hard = make_scene(seed, "easy"), make_scene(seed, "hard")
        assert not easy.obstacles and len(hard.obstacles) == 1
        assert all(g.approach[2] == -1.0 for o in easy.objects for g in o.grasps)
        assert any(g.approach[2] == 0.0 for o in hard.objects for g in o.grasps)

        def gap(scene):
            xy = np.array([o.box.center[:2] for o in scene.objects])
            d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
            return d[np.triu_indices(len(xy), 1)].min()

        assert gap(easy) >= 0.18 and gap(hard) >= 0.13
        wall = hard.obstacles[0]
        assert hard.start_position[0] < wall.center[0] < min(o.box.center[0] for o in hard.objects)


def test_bad_scene_requests_raise():
    with pytest.raises(ValueError, match="difficulty"):
        make_scene(0, "medium")
    with pytest.raises(ValueError, match="3-8"):
        make_scene(0, "easy", n_objects=9)
