from clients.keyboard import ANGULAR_SPEED, LINEAR_SPEED, belief_bars, twist_from_keys


def test_held_keys_make_a_twist_and_opposites_cancel():
    linear, angular = twist_from_keys({"w", "r", "j"})
    assert linear == [LINEAR_SPEED, 0.0, LINEAR_SPEED]
    assert angular == [0.0, 0.0, ANGULAR_SPEED]
    assert twist_from_keys({"a", "d", "x"}) == ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])


def test_belief_bars_mark_the_prediction_and_scale_with_probability():
    lines = belief_bars([0.7, 0.2, 0.1], ["mug", "box", "can"], predicted=0, width=40)
    assert lines[0].startswith(">") and not lines[1].startswith(">")
    assert lines[0].count("#") > lines[1].count("#") > lines[2].count("#")
    assert lines[0].endswith("0.70")
