"""Legible motion for observers outside the model's family (`assist bench legibility`,
section `outside`, its generation figures): does motion made for what the learner learned of
an observer read earlier to that observer than motion made for the prior?

For an observer after its active answers, each goal of its scene gets three motions:

    predictable     the straight line, cues neutral
    prior_legible   legible for the mean of the prior the learner started from (a new user's
                    prior: cues on, not personalised)
    learned         legible for the learner's posterior, averaged over POSTERIOR_SAMPLE of
                    its particles rather than at its mean (learners/legibility/legible.py)

each played by the arm (learners/legibility/playback.py `track`; the legible ones then
optimised on the joints, learners/legibility/legible_joints.py, as the in-family bench
does), and read by the observer itself as played: P(its answer is the goal) at 40% of the
motion. The learner's own
expectation of the gain (learned minus prior-legible under its posterior) is reported beside
the observer's. Also the trust region's C/C* (of the motion made and the motion played) and
the arm's clearance on its collision spheres (and the grasp point's).
"""

from __future__ import annotations

import numpy as np

from bench.legibility_pools import pools_of, scene_of
from learners.base.geometry import quat_to_matrix
from learners.legibility.committee import POSTERIOR_SAMPLE, Committee, padded
from learners.legibility.cue_bank import bank_features
from learners.legibility.legible import generate, predictable
from learners.legibility.legible_joints import on_joints
from learners.legibility.observer import Theta, answer_probabilities
from learners.legibility.playback import end_rotation, hand_rotations, track
from learners.motion.chomp import ChompSettings

AT = 0.4  # of the motion
READS_BELOW = 0.8  # the pooled figure's observers: the prior-legible motion reads below this
KINDS = ("predictable", "prior_legible", "learned")
BOOTSTRAP = 2000


def _at(snippet) -> int:
    return round(AT * (len(snippet.times) - 1))


def _expected(layout, snippet, goal: int, posterior: Theta) -> float:
    """The learner's expectation of P(answer = goal) at AT, over its posterior sample."""
    features = bank_features(layout, snippet)[_at(snippet)]
    return float(np.mean(answer_probabilities(features, posterior)[:, goal]))


def prior_mean(start: Committee) -> Theta:
    """The prior's mean over the bank's cues (what prior-legible motion is made for)."""
    mean = start.mean()
    return Theta(padded(mean.weights), mean.beta, mean.threshold)


def generation_of(observer, scene_seed: int, prior: Theta, learned: Committee) -> list[dict]:
    """Each goal's three motions for one observer, as the arm plays them, and their scores."""
    layout, fields, _ = pools_of(scene_seed)
    scene, start_joints = scene_of(scene_seed)
    from sim.panda import panda_model

    robot = panda_model()
    start = quat_to_matrix(scene.start_orientation)
    posterior = learned.sample(POSTERIOR_SAMPLE)
    margin = ChompSettings().margin
    rows = []
    for goal in range(len(layout.goals)):
        thetas = {"prior_legible": prior, "learned": posterior}
        made = {name: generate(layout, goal, t, fields[goal]) for name, t in thetas.items()}
        snippets = {"predictable": predictable(layout, goal)}
        snippets.update({name: m.snippet for name, m in made.items()})
        end = end_rotation(scene, goal)
        tracked = {
            name: track(
                robot, start_joints, snippet, hand_rotations(snippet, start, end), fields[goal]
            )
            for name, snippet in snippets.items()
        }
        # the legible ones then optimised on the joints for the model each was made for
        # (learners/legibility/legible_joints.py: back into the trust region where the arm
        # could not follow the hand-space motion), as the in-family bench plays them
        on_arm = {
            name: on_joints(robot, layout, goal, t, fields[goal], tracked[name])
            for name, t in thetas.items()
        }
        shown = {"predictable": tracked["predictable"].snippet}
        shown.update({name: m.snippet for name, m in on_arm.items()})
        rows.append(
            {
                "goal": goal,
                "p_correct_at_0_4": {
                    name: float(observer.distributions(layout, s)[_at(s), goal])
                    for name, s in shown.items()
                },
                "expected_at_0_4": {
                    name: _expected(layout, shown[name], goal, posterior) for name in made
                },
                "cost_ratio": max(
                    *(m.cost_ratio for m in made.values()),
                    *(m.cost_ratio for m in on_arm.values()),
                ),
                "collision_free": min(
                    tracked["predictable"].clearance, *(m.clearance for m in on_arm.values())
                )
                >= margin,
                "grasp_point_clear": min(m.clearance for m in made.values()) >= margin,
            }
        )
    return rows


def interval(values: np.ndarray, seed: int) -> tuple[float, float]:
    """A bootstrap 95% interval of the mean (NaN for fewer than two values)."""
    if len(values) < 2:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = values[rng.integers(len(values), size=(BOOTSTRAP, len(values)))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)


def generation_figures(rows: list[dict], seed: int = 0) -> dict:
    """Over observers' generation rows (each a list of goals' rows): the pooled figures."""
    rows = [r for r in rows if r]
    if not rows:
        return {"observers": 0, "motions": 0}
    motions = [m for r in rows for m in r]

    def mean_of(r: list[dict], name: str) -> float:
        return float(np.mean([m["p_correct_at_0_4"][name] for m in r]))

    gains = np.array([mean_of(r, "learned") - mean_of(r, "prior_legible") for r in rows])
    below = np.array([mean_of(r, "prior_legible") < READS_BELOW for r in rows])
    expected = np.array(
        [
            np.mean(
                [m["expected_at_0_4"]["learned"] - m["expected_at_0_4"]["prior_legible"] for m in r]
            )
            for r in rows
        ]
    )
    out = {
        "observers": len(rows),
        "motions": len(motions),
        "p_correct_at_0_4": {k: float(np.mean([mean_of(r, k) for r in rows])) for k in KINDS},
        "learned_minus_prior_legible_at_0_4_all": float(gains.mean()),
        "observers_reading_prior_legible_below_0_8": int(below.sum()),
        "expected_gain_at_0_4": float(expected.mean()),
        "max_cost_ratio": float(max(m["cost_ratio"] for m in motions)),
        "collision_free_rate": float(np.mean([m["collision_free"] for m in motions])),
        "grasp_point_clear_rate": float(np.mean([m["grasp_point_clear"] for m in motions])),
    }
    low, high = interval(gains, seed)
    out["learned_minus_prior_legible_at_0_4_all_ci_low"] = low
    out["learned_minus_prior_legible_at_0_4_all_ci_high"] = high
    if below.any():
        picked = gains[below]
        out["learned_minus_prior_legible_at_0_4"] = float(picked.mean())
        low, high = interval(picked, seed)
        out["learned_minus_prior_legible_at_0_4_ci_low"] = low
        out["learned_minus_prior_legible_at_0_4_ci_high"] = high
    return out
