"""What several tests build: one simulated user's episode in process."""

from __future__ import annotations

from learners.assist.arbitration import arbitration_from_spec
from learners.assist.assistance import Assistant, PPolicy, StraightLineP
from learners.intent.prediction import GoalPredictor
from sim.episode import EpisodeResult, EpisodeSpec, result_of, run_episode
from sim.users import UserParams


def assistant(world, arbitration: str, p_policy: PPolicy | None = None) -> Assistant:
    goals = world.scene.goal_set()
    return Assistant(
        GoalPredictor(goals), arbitration_from_spec(arbitration), p_policy or StraightLineP(goals)
    )


def episode(
    world,
    params: UserParams,
    goal: int,
    arbitration: str,
    seed: int,
    decoy: int | None = None,
    p_policy: PPolicy | None = None,
    keep_trace: bool = False,
) -> EpisodeResult:
    """A simulated user's episode in `world`, assisted with the straight-line P or `p_policy`."""
    spec = EpisodeSpec(params, goal, arbitration, seed, decoy, keep_trace)
    user = spec.user(world.scene, world.control_dt)
    demo = run_episode(world, assistant(world, arbitration, p_policy), user)
    return result_of(demo, goal, keep_trace)
