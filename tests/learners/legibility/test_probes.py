"""A held-out probe's motion, as the arm plays it: the legible one reads its goal earlier,
to the observer it was made for, than the predictable one (the study's figure's direction,
pinned small and seeded), and both end at the goal."""

import numpy as np

from learners.base.geometry import quat_to_matrix
from learners.legibility.committee import padded
from learners.legibility.cue_bank import bank_features
from learners.legibility.observer import Theta, answer_probabilities, layout_of
from learners.legibility.playback import reach
from learners.legibility.probes import probe_motion
from learners.motion.sdf import geometry_field
from sim.panda import REST_POSTURE, panda_model
from sim.scenes import make_scene

READER = Theta(padded(np.array([0.2, 0.4, 0.4])), np.array(15.0), np.array(0.5))


def test_a_legible_probe_reads_its_goal_earlier_than_a_predictable_one():
    scene = make_scene(3, "legibility")
    layout = layout_of(scene)
    robot = panda_model()
    start = reach(
        robot,
        REST_POSTURE,
        scene.start_position,
        quat_to_matrix(scene.start_orientation),
        iterations=300,
    )
    goal = 1  # the middle one: the path alone cannot make it legible
    field = geometry_field(scene, leave_out=goal)
    shown = {}
    for name, theta in (("predictable", None), ("legible", READER)):
        joints, snippet = probe_motion(robot, scene, layout, field, start, goal, theta)
        assert joints.shape == (len(snippet.times), 7)
        end = snippet.positions[-1]
        assert np.linalg.norm(end - layout.goals[goal]) < 0.03  # it reaches the goal
        at = round(0.4 * (len(snippet.times) - 1))
        features = bank_features(layout, snippet)[at]
        shown[name] = float(answer_probabilities(features, READER)[0][goal])
    assert shown["legible"] > shown["predictable"] + 0.1
