"""How this user reads the robot's motion: the observer model of the legibility learner.

An observer watches the robot's hand from the start S to where it is now, Q, and answers
with a goal or "not sure". Each goal g gets an evidence score from three cues, each 0 for a
motion that shows nothing yet and in units of about one between neighbouring goals at
mid-reach when the cue points at one of them (PATH_SCALE, FACING_SCALE, APERTURE_SCALE), so
that the weights compare like with like:

    path         (|S - g| - |Q - g| - L(S->Q)) / PATH_SCALE: eq. 8 of Dragan, Lee &
                 Srinivasa (HRI 2013) in log form, straight lines as the optimal costs C*
                 and the path's length so far as C. It is 0 while the hand has come
                 straight at g and drops as the hand strays from g's way; a path that strays
                 from every goal's way makes every goal less likely against "not sure" (the
                 "belief in neither goal" of RSS 2013).
    orientation  how much more the gripper faces g than a neutral hand (approach axis
                 straight down) at the same place would: the cosine of the angle between the
                 approach axis and the direction to g, less that of the down axis, over
                 FACING_SCALE. A hand that turns is read; one that does not says nothing.
    aperture     -|opening - preshape(g)| / APERTURE_SCALE, preshape(g) the object's width
                 across the fingers plus PRESHAPE_CLEARANCE, gated by how far the hand has
                 closed from open (in APERTURE_SCALEs, at most 1): an open hand says
                 nothing, a hand closed to an object's size points at it and away from
                 wider and narrower ones alike.

The answer model has the user's parameters theta: cue weights w (on the simplex: the
rationality carries the scale), a rationality beta, and a "not sure" threshold tau. The
observer's belief over the goals is pi = softmax(beta w.phi); they pick a goal from it and
say "not sure" instead with a logit of its own, SHARPNESS (tau - pi_g): unless the goal
they picked holds about tau of their belief. A fixed lapse mixes in answers at random:

    P(g | snippet to tau; theta) = (1 - LAPSE) pi_g (1 - u_g)  + LAPSE / (G + 1)
    P(not sure | ...)            = (1 - LAPSE) sum_g pi_g u_g  + LAPSE / (G + 1),
    u_g = sigmoid(SHARPNESS (tau - pi_g))

The cues are read with the same weight all through the reach (an observer who reads them
only late is one of the simulated kinds the model does not contain). Legibility (eq. 9) is
the time-weighted mean of P(true goal) with f(t) = T - t. Pure numpy; everything is
vectorised over a batch of theta (the belief's particles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learners.base.geometry import quat_to_matrix
from learners.base.scene import Scene

CUES = ("path", "orientation", "aperture")
LAPSE = 0.03
SHARPNESS = 20.0  # of the not-sure logit: from 27% to 73% over +-0.05 of belief around tau
PATH_SCALE = 0.02  # m of detour from a goal's straight way: one unit of evidence against it
FACING_SCALE = 0.15  # of cosine
APERTURE_SCALE = 0.015  # m of misfit
PRESHAPE_CLEARANCE = 0.015  # m: a hand preshaped to an object opens this much wider
OPEN = 0.08  # m: the Panda's fingers wide open, as every motion starts
DOWN = np.array([0.0, 0.0, -1.0])  # the neutral approach axis


@dataclass(frozen=True)
class Layout:
    """What an observer knows of a scene: where the hand starts, where each goal is (its
    grasp point) and how wide each object is across the fingers."""

    start: np.ndarray
    goals: np.ndarray  # (G, 3)
    widths: np.ndarray  # (G,)

    @property
    def preshapes(self) -> np.ndarray:
        return self.widths + PRESHAPE_CLEARANCE


def layout_of(scene: Scene) -> Layout:
    """A scene as its observer sees it: each goal at its first grasp's point, as wide as
    the object is across the fingers of its narrowest grasp."""
    goals, widths = [], []
    for obj in scene.objects:
        axes = obj.box.rotation()
        spans = [
            2.0 * float(np.abs(axes.T @ quat_to_matrix(g.orientation)[:, 1]) @ obj.box.half_extents)
            for g in obj.grasps
        ]
        goals.append(obj.grasps[int(np.argmin(spans))].position)
        widths.append(min(spans))
    return Layout(np.asarray(scene.start_position, float), np.array(goals), np.array(widths))


@dataclass(frozen=True)
class Snippet:
    """A motion of the hand, sampled at `times` (from 0 to its end T): grasp-point
    positions, unit approach axes and gripper openings (m). A query shows it up to a stop."""

    times: np.ndarray  # (K,)
    positions: np.ndarray  # (K, 3)
    approach: np.ndarray  # (K, 3)
    aperture: np.ndarray  # (K,)

    @property
    def duration(self) -> float:
        return float(self.times[-1])


@dataclass(frozen=True)
class Theta:
    """One observer's parameters, or a batch of them (leading axis M)."""

    weights: np.ndarray  # (M, 3) or (3,), on the simplex
    beta: np.ndarray  # (M,) or ()
    threshold: np.ndarray  # (M,) or (): tau

    def batch(self) -> Theta:
        return Theta(
            np.atleast_2d(self.weights), np.atleast_1d(self.beta), np.atleast_1d(self.threshold)
        )

    def rows(self) -> np.ndarray:
        """A batch as rows (weights..., beta, threshold): how a posterior is stored."""
        theta = self.batch()
        return np.column_stack([theta.weights, theta.beta, theta.threshold])

    @staticmethod
    def of_rows(rows: np.ndarray) -> Theta:
        """A batch from rows (weights..., beta, threshold)."""
        rows = np.asarray(rows, dtype=float)
        return Theta(rows[:, :-2], rows[:, -2], rows[:, -1])


def path_lengths(positions: np.ndarray) -> np.ndarray:
    """The path length from the first sample to each one."""
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def cue_features(layout: Layout, snippet: Snippet) -> np.ndarray:
    """Every sample's evidence for every goal, per cue: (K, G, 3)."""
    here = snippet.positions[:, None, :]  # (K, 1, 3)
    to_goal = layout.goals[None, :, :] - here  # (K, G, 3)
    distance = np.linalg.norm(to_goal, axis=2)
    start_distance = np.linalg.norm(layout.goals - layout.start, axis=1)
    travelled = path_lengths(snippet.positions)[:, None]
    path = (start_distance[None, :] - distance - travelled) / PATH_SCALE
    turned = snippet.approach - DOWN
    facing = np.einsum("kgi,ki->kg", to_goal, turned) / np.maximum(distance, 1e-9) / FACING_SCALE
    closed = np.clip((OPEN - snippet.aperture) / APERTURE_SCALE, 0.0, 1.0)[:, None]
    misfit = np.abs(snippet.aperture[:, None] - layout.preshapes[None, :]) / APERTURE_SCALE
    aperture = -closed * misfit
    return np.stack([path, facing, aperture], axis=2)


def answer_probabilities(features: np.ndarray, theta: Theta) -> np.ndarray:
    """P(answer | features; theta) for each theta of the batch: features (..., G, 3) give
    (M, ..., G + 1), the last answer "not sure"."""
    theta = theta.batch()
    scores = np.ascontiguousarray(np.moveaxis(features @ theta.weights.T, -1, 0))  # (M, ..., G)
    extra = (1,) * (features.ndim - 2)
    logits = theta.beta.reshape(-1, *extra, 1) * scores
    belief = np.exp(logits - logits.max(axis=-1, keepdims=True))
    belief /= belief.sum(axis=-1, keepdims=True)
    unsure = 1.0 / (1.0 + np.exp(SHARPNESS * (belief - theta.threshold.reshape(-1, *extra, 1))))
    p = np.concatenate(
        [belief * (1.0 - unsure), np.sum(belief * unsure, axis=-1, keepdims=True)], axis=-1
    )
    return (1.0 - LAPSE) * p + LAPSE / p.shape[-1]


def answer_table(features: np.ndarray, theta: Theta) -> np.ndarray:
    """`answer_probabilities` for a query rule: stops (N, G, C) give (G + 1, N, M) in
    float32, answers first and particles last, so that each step is one contiguous (N, M)
    array per answer, and the predictive information's product over the particles needs
    no copy. A choice weighs 500 stops x 512 particles: this is about five times as fast
    as reducing over a last axis of G + 1."""
    f32 = np.float32
    theta = theta.batch()
    weights = theta.weights.astype(f32)
    beta, tau = theta.beta.astype(f32), theta.threshold.astype(f32)
    stops = np.asarray(features, dtype=f32)
    goals = stops.shape[1]
    table = np.empty((goals + 1, len(stops), len(weights)), f32)
    belief = table[:goals]
    for g in range(goals):
        np.matmul(stops[:, g, :], weights.T, out=belief[g])
    belief *= beta
    belief -= belief.max(axis=0)
    np.exp(belief, out=belief)
    belief /= belief.sum(axis=0)
    unsure = belief - tau  # then u_g = sigmoid(SHARPNESS (tau - pi_g)), times pi_g
    unsure *= SHARPNESS
    np.exp(unsure, out=unsure)
    unsure += 1.0
    np.reciprocal(unsure, out=unsure)
    unsure *= belief
    belief -= unsure
    unsure.sum(axis=0, out=table[goals])
    table *= 1.0 - LAPSE
    table += LAPSE / (goals + 1)
    return table


def legibility(times: np.ndarray, p_true: np.ndarray) -> float:
    """Eq. 9 of HRI 2013: the mean of P(true goal) over the motion weighted by f(t) = T - t
    (early moments count most), by the trapezoid rule."""
    weight = times[-1] - times
    return float(np.trapezoid(p_true * weight, times) / np.trapezoid(weight, times))


def time_to_correct(times: np.ndarray, probabilities: np.ndarray, goal: int) -> float:
    """The first time from which the true goal is the observer's likeliest answer to the
    end (not sure counts as an answer); the motion's end if it never is."""
    right = probabilities.argmax(axis=1) == goal
    wrong = np.flatnonzero(~right)
    if wrong.size == 0:
        return float(times[0])
    if wrong[-1] == len(times) - 1:
        return float(times[-1])
    return float(times[wrong[-1] + 1])
