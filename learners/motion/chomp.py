"""CHOMP (Ratliff et al. 2009) in joint space, with a goal set: the robot's repeatable motion.

A trajectory is n waypoints q_1..q_n after the fixed start q_0. It minimises

    U = smoothness + w_o obstacle + w_s self,   the end held on the goal set

    smoothness  n/2 sum_t ||q_t - q_{t-1}||^2 = 1/2 xi^T A xi + b^T xi + c, A = n K^T K
                (K: finite differences; the end is free, so A's last row is that of a
                free end)
    obstacle    1/n sum_t sum_s c(d(x_ts) - r_s): sphere s of the robot at waypoint t, d the
                scene's signed distance (learners/motion/sdf.py), c CHOMP's cost: 0 beyond
                epsilon, quadratic inside it, linear in penetration
    self        1/n sum_t sum_(a,b) c(|x_ta - x_tb| - r_a - r_b) over sphere pairs on links
                that are not neighbours
and is updated covariantly, xi <- xi - step A^{-1} grad U, so a push on one waypoint moves its
neighbours smoothly. Joint limits are kept by clipping after each update. After each update
the last waypoint is projected onto a grasp of the goal set (damped least squares on the
end, spread over the whole trajectory through A^{-1}, so the projection stays smooth): the
end may land on any grasp, and moves to another when that one is much nearer (goal-set
CHOMP, Dragan, Ratliff & Srinivasa 2011). The grasp is chosen by position error plus
rho^2 times the squared rotation error.

Deterministic: the initial trajectory is the straight joint-space line to an IK solution
found by damped least squares from the start, the iterations are a fixed computation, so the
same task gives the same trajectory bit for bit. Pure numerics: the chain, its spheres and
the field come in from outside (sim/panda.py, sim/sdf.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from learners.base.geometry import quat_to_matrix
from learners.motion.kinematics import Chain, cross
from learners.motion.sdf import BoxField

MAX_PROJECTION = 0.2  # rad: the largest joint step of one projection step
END_ANGLE = math.radians(5.0)  # a plan must end this near a grasp's orientation (and 1 cm)


class PlanningError(ValueError):
    """A task the optimiser refuses: NaN joints, a start in collision, an unreachable goal."""


@dataclass(frozen=True)
class ChompSettings:
    waypoints: int = 50
    iterations: int = 30
    warm_iterations: int = 6
    step: float = 0.2
    obstacle_weight: float = 30.0
    self_weight: float = 1.0
    project_steps: int = 10
    max_update: float = 0.05  # rad: the most a joint of a waypoint moves in one iteration
    epsilon: float = 0.04  # m: the obstacle cost starts this far from a surface
    rho: float = 0.1  # m per radian, in choosing the nearest grasp
    margin: float = 0.005  # m: the clearance a trajectory must keep to count as clear
    # m: how far two of the robot's own spheres may overlap and still count as clear. The
    # spheres hold every vertex of their link, so they reach a few cm past its surface; at
    # a folded wrist (link 5 and the hand) they overlap by millimetres while the links do not.
    self_tolerance: float = 0.01
    ik_iterations: int = 200


@dataclass(frozen=True)
class RobotModel:
    """What the optimiser knows of the robot: its chain, collision spheres (link index,
    centre in the link's frame, radius), the sphere pairs that may not touch, and the link
    whose frame must reach the grasp."""

    chain: Chain
    sphere_links: np.ndarray
    sphere_centers: np.ndarray
    sphere_radii: np.ndarray
    self_pairs: np.ndarray
    tool_link: int


@dataclass(frozen=True)
class GraspSet:
    """Grasp poses of the tool link: positions (G, 3) and orientations as quaternions (G, 4)."""

    positions: np.ndarray
    quats: np.ndarray
    rotations: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "rotations", np.array([quat_to_matrix(q) for q in self.quats]))


@dataclass
class Plan:
    trajectory: np.ndarray  # (n + 1, dof), the start first
    grasp: int
    clearance: float  # m: the least sphere distance to the scene over the waypoints
    self_clearance: float
    end_position_error: float  # m
    end_angle_error: float  # rad
    smoothness: float
    iterations: int
    goals: GraspSet | None = None  # the grasps it may end on (those reachable from its start)

    def ok(
        self, settings: ChompSettings, position_tol: float = 0.01, angle_tol: float = END_ANGLE
    ) -> bool:
        return (
            self.clearance >= settings.margin
            and self.self_clearance >= -settings.self_tolerance
            and self.end_position_error <= position_tol
            and self.end_angle_error <= angle_tol
        )


def _cost(d: np.ndarray, epsilon: float) -> tuple[np.ndarray, np.ndarray]:
    """CHOMP's obstacle cost of a clearance d, and its derivative."""
    quadratic = (d >= 0) & (d < epsilon)
    cost = np.where(
        d < 0, epsilon / 2 - d, np.where(quadratic, (epsilon - d) ** 2 / (2 * epsilon), 0.0)
    )
    slope = np.where(d < 0, -1.0, np.where(quadratic, (d - epsilon) / epsilon, 0.0))
    return cost, slope


def _rotation_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """A rotation vector (..., 3) that turns `current` toward `target` (small-angle exact)."""
    columns = cross(np.swapaxes(current, -1, -2), np.swapaxes(target, -1, -2))
    return 0.5 * np.sum(columns, axis=-2)


class Chomp:
    """One robot in one scene; plans toward goal sets from any start."""

    def __init__(
        self, robot: RobotModel, distance: BoxField, settings: ChompSettings = ChompSettings()
    ):
        self.robot, self.field, self.settings = robot, distance, settings
        n = settings.waypoints
        k = np.eye(n) - np.eye(n, k=-1)
        self.A = n * k.T @ k
        self.A_inv = np.linalg.inv(self.A)
        # +1 where a pair's first sphere is, -1 its second: pair forces to sphere forces
        pairs = robot.self_pairs
        self._pair_incidence = np.zeros((len(pairs), len(robot.sphere_radii)))
        self._pair_incidence[np.arange(len(pairs)), pairs[:, 0]] = 1.0
        self._pair_incidence[np.arange(len(pairs)), pairs[:, 1]] = -1.0

    # --- the pieces of U --------------------------------------------------------------------

    def _smoothness(self, start: np.ndarray, xi: np.ndarray) -> tuple[float, np.ndarray]:
        n = len(xi)
        velocity = np.diff(np.vstack([start, xi]), axis=0)
        grad = n * (velocity - np.vstack([velocity[1:], np.zeros_like(velocity[:1])]))
        return 0.5 * n * float(np.sum(velocity**2)), grad

    def _spheres(self, xi: np.ndarray, jacobians: bool = True):
        r = self.robot
        return r.chain.points(xi, r.sphere_links, r.sphere_centers, jacobians)

    def _obstacle(self, points) -> tuple[float, np.ndarray, float]:
        """The obstacle cost and its gradient per sphere position (t, s, 3)."""
        d, normal = self.field.distance(points)
        clearance = d - self.robot.sphere_radii[None]
        cost, slope = _cost(clearance - self.settings.margin, self.settings.epsilon)
        n = len(points)
        return float(cost.sum()) / n, slope[..., None] * normal / n, float(clearance.min())

    def _self(self, points) -> tuple[float, np.ndarray, float]:
        """The self-collision cost and its gradient per sphere position (t, s, 3)."""
        pairs = self.robot.self_pairs
        if len(pairs) == 0:
            return 0.0, np.zeros_like(points), math.inf
        a, b = pairs[:, 0], pairs[:, 1]
        offset = points[:, a] - points[:, b]
        length = np.linalg.norm(offset, axis=-1)
        gap = length - self.robot.sphere_radii[a] - self.robot.sphere_radii[b]
        cost, slope = _cost(gap, self.settings.epsilon)
        n = len(points)
        push = slope[..., None] * offset / np.maximum(length, 1e-9)[..., None] / n
        grad = np.swapaxes(np.swapaxes(push, 1, 2) @ self._pair_incidence, 1, 2)
        return float(cost.sum()) / n, grad, float(gap.min())

    @staticmethod
    def _through(jac: np.ndarray, per_sphere: np.ndarray) -> np.ndarray:
        """Gradients per sphere position (t, s, 3) to joint space (t, dof), via J^T."""
        t, s, _, dof = jac.shape
        return (per_sphere.reshape(t, 1, s * 3) @ jac.reshape(t, s * 3, dof))[:, 0]

    def _tool(self, q: np.ndarray):
        """The tool frame at q: position, rotation, and its 6 x dof Jacobian."""
        chain = self.robot.chain
        frames, axes, origins = chain.frames(q[None])
        frame = frames[0, self.robot.tool_link]
        moved = chain.moves[self.robot.tool_link]
        linear = cross(axes[0], frame[:3, 3] - origins[0]).T * moved
        angular = axes[0].T * moved
        return frame[:3, 3], frame[:3, :3], np.vstack([linear, angular])

    def _goal_error(
        self, q: np.ndarray, goals: GraspSet, current: int | None = None, switch: bool = True
    ):
        """The grasp to head for, the 6-D error to it and the tool Jacobian. The nearest
        grasp, except that the `current` one is kept unless another is twice as near: near
        a tie, switching back and forth would undo each projection with the next."""
        position, rotation, jac = self._tool(q)
        dp = goals.positions - position
        dr = _rotation_error(rotation[None], goals.rotations)
        score = np.sum(dp**2, axis=1) + self.settings.rho**2 * np.sum(dr**2, axis=1)
        g = int(np.argmin(score))
        if current is not None and (not switch or score[g] > 0.5 * score[current]):
            g = current
        return g, np.concatenate([dp[g], dr[g]]), jac

    def objective(self, start: np.ndarray, xi: np.ndarray) -> tuple[float, np.ndarray]:
        """U without the goal (which the projection holds): its value and gradient (n, dof)."""
        s = self.settings
        points, jac = self._spheres(xi)
        smoothness, grad = self._smoothness(start, xi)
        obstacle, g_obstacle, _ = self._obstacle(points)
        own, g_self, _ = self._self(points)
        grad = grad + self._through(jac, s.obstacle_weight * g_obstacle + s.self_weight * g_self)
        return smoothness + s.obstacle_weight * obstacle + s.self_weight * own, grad

    # --- solving -----------------------------------------------------------------------------

    def _ik(self, start: np.ndarray, goals: GraspSet, grasp: int) -> np.ndarray | None:
        """Damped least squares from the start to one grasp, within the limits."""
        chain = self.robot.chain
        q = start.copy()
        target = GraspSet(goals.positions[grasp : grasp + 1], goals.quats[grasp : grasp + 1])
        for _ in range(self.settings.ik_iterations):
            _, error, jac = self._goal_error(q, target)
            if np.linalg.norm(error[:3]) < 1e-4 and np.linalg.norm(error[3:]) < 1e-3:
                return q
            step = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), error)
            scale = min(1.0, 0.3 / max(1e-12, float(np.abs(step).max())))
            q = np.clip(q + scale * step, chain.lower, chain.upper)
        return None

    def _check(self, start: np.ndarray) -> np.ndarray:
        start = np.asarray(start, dtype=float)
        chain = self.robot.chain
        if start.shape != (chain.dof,) or not np.all(np.isfinite(start)):
            raise PlanningError(f"the start needs {chain.dof} finite joint values, got {start}")
        if np.any(start < chain.lower - 1e-6) or np.any(start > chain.upper + 1e-6):
            raise PlanningError(f"the start {start.round(3).tolist()} is past the joint limits")
        points, _ = self._spheres(start[None], jacobians=False)
        clearance = float((self.field.distance(points)[0] - self.robot.sphere_radii).min())
        if clearance < 0:
            raise PlanningError(f"the start is in collision (a sphere {-clearance:.3f} m deep)")
        return start

    def straight_line_clear(self, start: np.ndarray, goals: GraspSet) -> bool:
        """Whether the initial trajectory (the straight joint-space line) is already clear:
        a task with nothing in the way."""
        line, reachable = self.initial(self._check(start), goals)
        return self._finish(start, reachable, line, 0).clearance >= self.settings.margin

    def initial(self, start: np.ndarray, goals: GraspSet) -> tuple[np.ndarray, GraspSet]:
        """The straight joint-space line to the nearest grasp that IK reaches from the start,
        and the goal set cut down to the grasps it reaches (the others cannot be ended on)."""
        lines, kept = self._lines(start, goals)
        return lines[0], kept

    def _lines(self, start: np.ndarray, goals: GraspSet) -> tuple[list[np.ndarray], GraspSet]:
        """Straight joint-space lines to every grasp IK reaches, the nearest first."""
        ends = [(g, self._ik(start, goals, g)) for g in range(len(goals.positions))]
        ends = [(g, q) for g, q in ends if q is not None]
        if not ends:
            raise PlanningError("no grasp of the goal set is reachable within the joint limits")
        ends.sort(key=lambda item: float(np.sum((item[1] - start) ** 2)))
        reachable = sorted(g for g, _ in ends)
        t = np.linspace(0.0, 1.0, self.settings.waypoints + 1)[1:, None]
        kept = GraspSet(goals.positions[reachable], goals.quats[reachable])
        return [start + t * (end - start) for _, end in ends], kept

    def optimise(
        self,
        start: np.ndarray,
        goals: GraspSet,
        xi: np.ndarray,
        iterations: int,
        grasp: int | None = None,
    ) -> Plan:
        """`grasp`: the grasp the end holds to unless another is near (a warm replan keeps
        its plan's; left free, symmetric grasps of one object made the end flip between
        wrist turns from one replan to the next, and the hand dipped on the way)."""
        s, chain = self.settings, self.robot.chain
        for _ in range(iterations):
            _, grad = self.objective(start, xi)
            update = s.step * (self.A_inv @ grad)
            update *= min(1.0, s.max_update / max(1e-12, float(np.abs(update).max())))
            xi = np.clip(xi - update, chain.lower, chain.upper)
            xi, grasp = self._project(xi, goals, s.project_steps, grasp)
        return self._finish(start, goals, xi, iterations, grasp)

    def _project(
        self, xi: np.ndarray, goals: GraspSet, steps: int, grasp: int | None = None
    ) -> tuple[np.ndarray, int]:
        """Move the end onto its grasp (damped least squares, at most MAX_PROJECTION rad a
        step), the correction spread over the trajectory through A^{-1}: goal-set CHOMP's
        projection in the A metric. The end may move to another grasp of the set when that
        one is much nearer and a small step away; a far switch (the wrist turned round)
        would drag the whole trajectory into the joint limits."""
        chain = self.robot.chain
        spread = self.A_inv[:, -1] / self.A_inv[-1, -1]
        nearest, error, jac = self._goal_error(xi[-1], goals, grasp)
        step = jac.T @ np.linalg.solve(jac @ jac.T + 1e-5 * np.eye(6), error)
        if grasp is not None and nearest != grasp and np.abs(step).max() > MAX_PROJECTION:
            _, error, jac = self._goal_error(xi[-1], goals, grasp, switch=False)
        else:
            grasp = nearest
        for _ in range(steps):
            if np.linalg.norm(error[:3]) < 1e-4 and np.linalg.norm(error[3:]) < 1e-3:
                break
            step = jac.T @ np.linalg.solve(jac @ jac.T + 1e-5 * np.eye(6), error)
            step *= min(1.0, MAX_PROJECTION / max(1e-12, float(np.abs(step).max())))
            xi = np.clip(xi + np.outer(spread, step), chain.lower, chain.upper)
            _, error, jac = self._goal_error(xi[-1], goals, grasp, switch=False)
        return xi, grasp

    def _finish(
        self, start: np.ndarray, goals: GraspSet, xi: np.ndarray, iterations: int, grasp=None
    ) -> Plan:
        xi, g = self._project(xi, goals, 30, grasp)
        _, error, _ = self._goal_error(xi[-1], goals, g, switch=False)
        points, _ = self._spheres(self._dense(start, xi), jacobians=False)
        clearance = float((self.field.distance(points)[0] - self.robot.sphere_radii).min())
        self_clearance = math.inf
        if len(self.robot.self_pairs):
            a, b = self.robot.self_pairs.T
            gap = np.linalg.norm(points[:, a] - points[:, b], axis=-1)
            self_clearance = float(
                (gap - self.robot.sphere_radii[a] - self.robot.sphere_radii[b]).min()
            )
        smoothness, _ = self._smoothness(start, xi)
        return Plan(
            np.vstack([start, xi]),
            g,
            clearance,
            self_clearance,
            float(np.linalg.norm(error[:3])),
            float(np.linalg.norm(error[3:])),
            smoothness,
            iterations,
        )

    @staticmethod
    def _dense(start: np.ndarray, xi: np.ndarray, between: int = 2) -> np.ndarray:
        """The waypoints and `between` states between each pair: what the check sees."""
        path = np.vstack([start, xi])
        t = np.linspace(0.0, 1.0, between + 2)[:-1, None, None]
        steps = path[:-1][None] + t * np.diff(path, axis=0)[None]
        return np.vstack([steps.transpose(1, 0, 2).reshape(-1, path.shape[1]), path[-1:]])

    def plan(self, start: np.ndarray, goals: GraspSet) -> Plan:
        """A trajectory from `start` to any grasp of `goals`, from a cold start."""
        start = self._check(start)
        lines, reachable = self._lines(start, goals)
        best = None
        for xi in lines:  # the nearest grasp first; the others where that one fails
            plan = self.optimise(start, reachable, xi, self.settings.iterations)
            plan.goals = reachable
            if plan.ok(self.settings):
                return plan
            if best is None or plan.clearance > best.clearance:
                best = plan
        return best

    def replan(self, start: np.ndarray, goals: GraspSet, previous: Plan) -> Plan:
        """From a new start (the arm moved), reusing the last trajectory: its waypoints are
        shifted by the start's move, fading linearly to nothing at the end (which the goal
        holds), then a few iterations more; as many again while the result is not clear, and a
        cold plan if it still is not."""
        start = self._check(start)
        xi = previous.trajectory[1:]
        shift = start - previous.trajectory[0]
        fade = 1.0 - np.arange(1, len(xi) + 1) / len(xi)
        xi = np.clip(xi + np.outer(fade, shift), self.robot.chain.lower, self.robot.chain.upper)
        reachable = previous.goals if previous.goals is not None else goals
        warm = self.settings.warm_iterations
        plan = self.optimise(start, reachable, xi, warm, previous.grasp)
        if not plan.ok(self.settings):
            plan = self.optimise(
                start, reachable, plan.trajectory[1:], self.settings.iterations, plan.grasp
            )
        if not plan.ok(self.settings):
            return self.plan(start, goals)
        plan.goals = reachable
        return plan
