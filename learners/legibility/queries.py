"""Queries for the legibility learner: which motion to show next, and up to when.

A query is a motion toward a true goal, shown up to a stop. The motion combines
    a path       predictable, or legible under a position-only observer at two trust-region
                 sizes (made once per scene by learners/legibility/legible.py, so they repeat);
    orientation  neutral (the approach axis straight down, as at the start), turned early
                 toward the goal, or turned early toward a distractor (the goal's nearest
                 neighbour): a tilt of TILT toward the object, in by 30% of the motion and
                 out again by its end, where the top grasp needs the axis down;
    aperture     neutral (open), preshaped early to the goal, or to the distractor;
    stop         a fraction of the motion.
The cue-conflict variants (a cue pointing at the distractor while the path goes to the goal)
are what separate the cue weights: with every cue pointing the same way, the weights move
together and cannot be told apart.

Active queries are chosen by RULE: the mutual information between the answer and theta
under the belief ("mi", APReL's `mutual_information`, in nats: H(E_theta p(a)) - E_theta
H(p(a | theta))), the most expected predictive information about the answers over the pool
("epig", the default), or a query drawn with probability proportional to its EPIG
("epig-power": power acquisition, which covers the pool where the committee disagrees; it
wins outside the model's family and loses inside it, docs/science.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from learners.legibility.committee import Committee
from learners.legibility.cue_bank import bank_features
from learners.legibility.observer import DOWN, LAPSE, OPEN, SHARPNESS, Layout, Snippet
from learners.legibility.observer_belief import ObserverBelief, answer_observations

PATHS = ("predictable", "legible_small", "legible_large")
ORIENTATIONS = ("neutral", "goal", "distractor")
APERTURES = ("neutral", "goal", "distractor")
STOPS = (0.2, 0.35, 0.5, 0.65)
# "press when sure": the whole motion is shown, and the user stops it once sure. Its
# checkpoints are the STOPS (and the end): a press there says "not sure" at every one before.
# Press queries are chosen by the information of an answer at PRESS_STOP (that of the
# compound answer is not computed), one per motion.
PRESS_STOP = 0.5
TILT = math.radians(40.0)
CUE_RISE = 0.3  # of the motion: a cue is fully shown by then
# what an active choice is most informative about: theta, or answers; "epig-power" draws the
# query with probability proportional to its EPIG (power acquisition, Kirsch et al., TMLR
# 2023, beta 1): coverage of the pool where the committee disagrees, never of where it agrees
RULES = ("mi", "epig", "epig-power")
RULE = "epig"  # the learner's (docs/science.md: epig-power trades in-family speed for coverage)
CLOUD = 512  # particles drawn by weight for the predictive information
TARGETS = 64  # of the pool's stops, drawn afresh each choice: where the predictions count


@dataclass(frozen=True)
class Query:
    """One motion of the pool and where it stops; `features` are the cue bank's at the stop
    (learners/legibility/cue_bank.py)."""

    goal: int
    distractor: int
    path: str
    orientation: str
    aperture: str
    stop: float
    snippet: Snippet
    stop_index: int
    features: np.ndarray  # (G, C): C the bank's cues

    @property
    def cue_conflict(self) -> bool:
        return "distractor" in (self.orientation, self.aperture)

    def describe(self) -> dict:
        return {
            "goal": self.goal,
            "distractor": self.distractor,
            "path": self.path,
            "orientation": self.orientation,
            "aperture": self.aperture,
            "stop": self.stop,
        }


def _rise(progress: np.ndarray) -> np.ndarray:
    """0 at the start, 1 from CUE_RISE on (smoothstep)."""
    s = np.clip(progress / CUE_RISE, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def nearest_distractor(layout: Layout, goal: int) -> int:
    distance = np.linalg.norm(layout.goals - layout.goals[goal], axis=1)
    distance[goal] = np.inf
    return int(np.argmin(distance))


def tilted_approach(positions: np.ndarray, target: np.ndarray | None) -> np.ndarray:
    """Approach axes along a path: down, or tilted toward `target` early and back."""
    count = len(positions)
    if target is None:
        return np.tile(DOWN, (count, 1))
    progress = np.linspace(0.0, 1.0, count)
    angle = TILT * _rise(progress) * _rise(1.0 - progress)
    toward = target[None, :2] - positions[:, :2]
    toward /= np.maximum(np.linalg.norm(toward, axis=1, keepdims=True), 1e-9)
    horizontal = np.column_stack([toward, np.zeros(count)])
    return np.cos(angle)[:, None] * DOWN + np.sin(angle)[:, None] * horizontal


def preshaped_aperture(count: int, preshape: float | None) -> np.ndarray:
    """Openings along a path: open, or closing to `preshape` early."""
    if preshape is None:
        return np.full(count, OPEN)
    return OPEN + (preshape - OPEN) * _rise(np.linspace(0.0, 1.0, count))


def snippet_for(
    layout: Layout,
    times: np.ndarray,
    positions: np.ndarray,
    orientation_target: int | None,
    aperture_target: int | None,
) -> Snippet:
    target = None if orientation_target is None else layout.goals[orientation_target]
    preshape = None if aperture_target is None else float(layout.preshapes[aperture_target])
    return Snippet(
        times,
        positions,
        tilted_approach(positions, target),
        preshaped_aperture(len(positions), preshape),
    )


def build_pool(
    layout: Layout,
    paths: dict[tuple[int, str], tuple[np.ndarray, np.ndarray]],
    stops: tuple[float, ...] = STOPS,
) -> list[Query]:
    """Every combination of path, cues and stop for every goal. `paths[(goal, name)]` are
    (times, positions) of the hand. (The benchmark's controls are subsets of it, by each
    query's cues: bench/legibility.py.)"""
    pool = []
    for (goal, path), (times, positions) in sorted(paths.items()):
        distractor = nearest_distractor(layout, goal)
        for orientation in ORIENTATIONS:
            for aperture in APERTURES:
                targets = {"neutral": None, "goal": goal, "distractor": distractor}
                snippet = snippet_for(
                    layout, times, positions, targets[orientation], targets[aperture]
                )
                features = bank_features(layout, snippet)
                for stop in stops:
                    index = round(stop * (len(times) - 1))
                    pool.append(
                        Query(
                            goal,
                            distractor,
                            path,
                            orientation,
                            aperture,
                            stop,
                            snippet,
                            index,
                            features[index],
                        )
                    )
    return pool


def checkpoints(count: int) -> list[int]:
    """The samples of a motion of `count` where a press-when-sure answer is read."""
    return sorted({round(stop * (count - 1)) for stop in STOPS} | {count - 1})


def press_features(layout: Layout, query: Query, pressed_at: float) -> np.ndarray:
    """The evidence of a press at `pressed_at` (s into the motion): the cues at each
    checkpoint before the sample the user had seen then, and at that sample: (n, G, 3)."""
    times = query.snippet.times
    pressed = int(np.searchsorted(times, pressed_at + 1e-9, side="right")) - 1
    pressed = min(max(pressed, 0), len(times) - 1)
    features = bank_features(layout, query.snippet)
    seen = [k for k in checkpoints(len(times)) if k < pressed] + [pressed]
    return features[seen]


def mutual_information(belief: ObserverBelief, features: np.ndarray) -> np.ndarray:
    """I(answer; theta) under the belief for each candidate's stop features (N, G, C), in
    nats: H(E_theta p(a)) - E_theta H(p(a | theta)), the answer model of
    learners/legibility/observer.py. In float32, one contiguous (N, M) array per answer, in
    place: 500 candidates x 2000 particles is 5 million answer probabilities per answer, and
    this bounds the choice."""
    particles = belief.particles
    f32 = np.float32
    weights = particles.weights.T.astype(f32)
    beta, tau = particles.beta.astype(f32), particles.threshold.astype(f32)
    stops = features.astype(f32)
    goals = stops.shape[1]
    beliefs = [stops[:, g, :] @ weights for g in range(goals)]  # each (N, M)
    for logits in beliefs:
        logits *= beta
    top = np.maximum.reduce(beliefs)
    total = np.zeros_like(top)
    for logits in beliefs:
        logits -= top
        np.exp(logits, out=logits)
        total += logits
    np.reciprocal(total, out=total)
    unsure_total = np.zeros_like(top)
    for pi in beliefs:  # pi_g, then P(g) = pi_g (1 - u_g)
        pi *= total
        unsure = pi - tau
        unsure *= SHARPNESS
        np.exp(unsure, out=unsure)
        unsure += 1.0
        np.reciprocal(unsure, out=unsure)  # u_g = sigmoid(SHARPNESS (tau - pi_g))
        unsure *= pi
        unsure_total += unsure
        pi -= unsure
    w = belief.weights.astype(f32)
    conditional = np.zeros(len(stops), f32)
    marginal = np.zeros(len(stops), f32)
    for p in [*beliefs, unsure_total]:
        p *= 1.0 - LAPSE
        p += LAPSE / (goals + 1)
        mean = p @ w
        marginal += mean * np.log(mean)
        log_p = np.log(p)
        log_p *= p
        conditional += log_p @ w
    return (conditional - marginal).astype(float)


def information(weights: np.ndarray, probabilities: np.ndarray) -> np.ndarray:
    """I(answer; theta) for a cloud's weights (M,) and answer probabilities (A, N, M), in
    nats: `mutual_information` for any belief with a `table` (a committee's cloud)."""
    p = probabilities.astype(float)
    marginal = p @ weights  # (A, N)
    own = np.sum(p * np.log(p), axis=0) @ weights
    return own - np.sum(marginal * np.log(marginal), axis=0)


def _entropy(p: np.ndarray) -> np.ndarray:
    return -np.sum(p * np.log(p), axis=0, dtype=float)


def predictive_information(
    weights: np.ndarray, candidates: np.ndarray, targets: np.ndarray
) -> np.ndarray:
    """The expected predictive information gain (EPIG, Bickford Smith et al., AISTATS
    2023) of each candidate: the mean over the target stops x of I(a_q; a_x), the
    information the answer to q gives about the answers at x, for a cloud's weights (M,)
    and answer probabilities at the candidates (A, N, M) and at the targets (B, T, M).
    It rewards what the model's predictions over the pool need, not the parameters as
    such: a parameter the pool's answers do not depend on is worth nothing to learn.

    I(a_q; a_x) = sum J log J + H(a_q) + H(a_x), J the joint of the two answers over the
    cloud. J's last row and column follow from its margins, so the product over the cloud
    is made for the others alone, (A - 1) N x (B - 1) T, in float32: it bounds the choice."""
    f32 = np.float32
    a, n, count = candidates.shape
    b, t, _ = targets.shape
    w = weights.astype(f32)
    left = (candidates[:-1] * w).reshape((a - 1) * n, count)
    right = targets[:-1].astype(f32).reshape((b - 1) * t, count)
    p_q = (candidates @ w).astype(f32)  # (A, N)
    p_x = (targets @ w).astype(f32)  # (B, T)
    joint = np.empty((a, n, b, t), f32)
    joint[:-1, :, :-1] = (left @ right.T).reshape(a - 1, n, b - 1, t)
    joint[:-1, :, -1] = p_q[:-1, :, None] - joint[:-1, :, :-1].sum(axis=2)
    joint[-1] = p_x[None] - joint[:-1].sum(axis=0)
    np.maximum(joint, f32(1e-30), out=joint)
    own = np.log(joint)
    own *= joint
    together = own.sum(axis=(0, 2), dtype=float).mean(axis=1)
    return together + _entropy(p_q) + _entropy(p_x).mean()


def choose_query(
    belief,
    features: np.ndarray,
    asked: set[int],
    active: bool,
    rng: np.random.Generator,
    rule: str = RULE,
) -> int:
    """The index of the next query: the most informative not yet asked (active), by the
    information about theta (`rule` "mi") or about the answers over the pool ("epig"); or
    one drawn at random among those not yet asked (the baseline). `belief` is an
    ObserverBelief or anything with its `table` (a committee)."""
    open_ = np.array([i for i in range(len(features)) if i not in asked])
    if open_.size == 0:
        raise ValueError("every query of the pool has been asked")
    if not active:
        return int(rng.choice(open_))
    if rule in ("epig", "epig-power"):
        targets = rng.choice(len(features), size=min(TARGETS, len(features)), replace=False)
        weights, p = belief.table(np.concatenate([features[open_], features[targets]]), CLOUD)
        gain = predictive_information(weights, p[:, : len(open_)], p[:, len(open_) :])
        if rule == "epig-power":
            share = np.maximum(gain, 0.0)
            total = share.sum()
            if total > 0.0:
                return int(rng.choice(open_, p=share / total))
    elif rule != "mi":
        raise ValueError(f"unknown query rule {rule!r}: one of {RULES}")
    elif isinstance(belief, ObserverBelief):
        gain = mutual_information(belief, features[open_])
    elif isinstance(belief, Committee) and len(belief.beliefs) == 1:
        ((name, member),) = belief.beliefs.items()
        gain = mutual_information(member, features[open_][..., : belief.widths[name]])
    else:
        gain = information(*belief.table(features[open_]))
    return int(open_[int(np.argmax(gain))])


class QuerySession:
    """One observer's queries: choose, show, record the answer, update the belief. The
    benchmark and the legibility service both run it."""

    def __init__(
        self,
        pool: list[Query],
        belief: ObserverBelief,
        active: bool = True,
        seed: int = 0,
        press: bool = False,
        rule: str = RULE,
    ):
        self.pool = pool
        self.rule = rule
        self.features = np.array([q.features for q in pool])
        self.belief = belief
        self.active = active
        self.rng = np.random.default_rng([seed, 7])
        self.asked: list[int] = []
        # press when sure: one query per motion, the others never chosen
        self._never = {i for i, q in enumerate(pool) if q.stop != PRESS_STOP} if press else set()

    def next_query(self) -> int:
        asked = set(self.asked) | self._never
        return choose_query(self.belief, self.features, asked, self.active, self.rng, self.rule)

    @property
    def available(self) -> int:
        """How many queries can be asked in all."""
        return len(self.pool) - len(self._never)

    def record(self, index: int, answer: int, features: np.ndarray | None = None) -> None:
        """A guess (goal index, or G for "not sure") at the query's stop; or, given the
        press's `features` (press_features), a press-when-sure answer."""
        if index in self.asked:
            raise ValueError(f"query {index} was answered already")
        seen = self.features[index] if features is None else features
        self.belief.update(answer_observations(seen, answer))
        self.asked.append(index)
