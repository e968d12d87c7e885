"""The PyBullet world: a table, a Panda and a scene, driven by end-effector twists.

One physics client per World (DIRECT unless `gui=True`). A twist is turned into joint
velocities by damped least squares on the grasp point's Jacobian, with a null-space pull
toward a comfortable posture; our code then enforces the joint velocity and position limits,
which PyBullet itself does not. Physics runs at 240 Hz under a 100 Hz control tick.
Objects are static: a bump does not move a goal.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from learners.base.geometry import rotation_error
from learners.base.goals import Grasp, grasped_goal
from learners.base.scene import TABLE, Box, Scene, SceneObject
from sim.panda import DATASHEET_LOWER, DATASHEET_UPPER, DATASHEET_VELOCITY, REST_POSTURE
from sim.quiet import quiet_c_output
from sim.scenes import OBJECT_COUNTS, make_scene

with quiet_c_output():
    import pybullet
    import pybullet_data
    from pybullet_utils.bullet_client import BulletClient


class _Client(BulletClient):
    """PyBullet bound to one physics client. BulletClient makes a new partial (and asks
    inspect) at every call; here each function is bound once, which counts at 240 Hz."""

    def __getattr__(self, name: str):
        attribute = super().__getattr__(name)
        if name != "disconnect" and isinstance(attribute, functools.partial):
            self.__dict__[name] = attribute
        return attribute


ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
GRASP_LINK_INDEX = 11  # PyBullet's index of sim.panda.GRASP_LINK_NAME
FINGER_OPEN = 0.04
DAMPING = 0.05
POSTURE_GAIN = 0.5
DAMPED_EYE = DAMPING**2 * np.eye(6)
JOINT_EYE = np.eye(7)
LIMIT_MARGIN = 0.02
MAX_HAND_SPEED = 0.5  # m/s: the grasp point never moves faster, whatever the command
# Rates are planned to this share of the hand's cap: the motors may run 5% over their
# rates, and joints that lag behind their targets fall out of step (measured: up to 9% over
# the planned speed under sign-flipping extreme twists; bench faults checks it at the hand)
HAND_SPEED_MARGIN = 0.85
VELOCITY_MARGIN = 0.99  # of each joint's limit, for the solver's rounding
# What the caps cannot hold, the joint guard does (`World.step_physics`): commands that
# drive the arm into the table, whose contact flings a joint past its limit for a few
# physics steps (measured before the guard: 0-19 windows in 3,600 of extreme input, up to
# 2.1x), and joints that lag their targets at abrupt reversals and carry the hand past its
# cap (up to 1.4x). The guard holds the hand a little under the cap: scaling a step's joint
# motion scales the hand's only to first order.
GUARD_MARGIN = 0.99
MOTOR_OVERRUN, MOTOR_SLACK = 1.05, 0.002  # a motor's cap: its rate x 1.05 + 0.002 rad/s
LEASH = 0.05
COLLISION_MARGIN = 0.003


@dataclass(frozen=True)
class HandState:
    position: np.ndarray
    orientation: np.ndarray
    linear_velocity: np.ndarray
    aperture: float


@dataclass(frozen=True)
class WorldState:
    """A snapshot of the whole simulation (`World.save_state`): PyBullet's bodies, joints
    and contacts, and what the controller holds (its joint targets, the fingers', the
    clocks), so a motion can be shown again from exactly there."""

    bullet_state: int
    commanded: np.ndarray
    motor_velocities: np.ndarray
    finger_target: float
    time: float
    physics_time: float


class World:
    """A Panda at a table with a scene's objects, stepped by twist commands."""

    def __init__(
        self,
        scene: Scene,
        gui: bool = False,
        physics_hz: float = 240.0,
        control_hz: float = 100.0,
        filtered: bool = False,
    ):
        """`filtered`: the scene's grasps are already known to be feasible (a scene this
        class filtered before), so the costly check is skipped."""
        self._last_jacobian: tuple[list[float], np.ndarray] | None = None
        self.physics_dt = 1.0 / physics_hz
        self.control_dt = 1.0 / control_hz
        with quiet_c_output():
            self.bullet = _Client(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
            self.bullet.setAdditionalSearchPath(pybullet_data.getDataPath())
            self.robot = self.bullet.loadURDF(
                "franka_panda/panda.urdf", useFixedBase=True, flags=pybullet.URDF_USE_SELF_COLLISION
            )
        self.bullet.setGravity(0, 0, -9.81)
        self.bullet.setTimeStep(self.physics_dt)
        self.table = self._add_box(TABLE, TABLE.color)
        infos = [self.bullet.getJointInfo(self.robot, j) for j in ARM_JOINTS]
        # the tighter of the URDF's limits and the datasheet's (sim/panda.py)
        self.lower = np.maximum([i[8] for i in infos], DATASHEET_LOWER)
        self.upper = np.minimum([i[9] for i in infos], DATASHEET_UPPER)
        self.max_velocity = np.minimum([i[11] for i in infos], DATASHEET_VELOCITY)
        # the joint guard's limits, as reciprocals (it runs every physics step)
        self._per_velocity_cap = (1.0 / self.max_velocity).tolist()
        self._per_step_cap = (1.0 / (self.max_velocity * self.physics_dt)).tolist()
        self._per_hand_cap = 1.0 / (MAX_HAND_SPEED * GUARD_MARGIN * self.physics_dt)
        self.finger_speed = self.bullet.getJointInfo(self.robot, FINGER_JOINTS[0])[11]
        self.obstacle_ids = [self._add_box(b, b.color) for b in scene.obstacles]
        self.object_ids = [self._add_box(o.box, o.box.color) for o in scene.objects]
        self.unreachable_ids = [self._add_box(b, b.color) for b in scene.unreachable]
        self.finger_target = FINGER_OPEN
        self.guarded_steps = 0  # physics steps the joint guard scaled back (for stats)
        self.start_joints: np.ndarray | None = None
        self.start_joints = self._solve_ik(scene.start_position, scene.start_orientation)
        self.scene = scene if filtered else scene.with_objects(self._reachable_objects(scene))
        if not filtered:  # object_ids[k] is scene.objects[k]; the rest stay as boxes
            kept = {o.name for o in self.scene.objects}
            ids = dict(zip([o.name for o in scene.objects], self.object_ids, strict=True))
            self.object_ids = [ids[o.name] for o in self.scene.objects]
            self.unreachable_ids += [ids[o.name] for o in scene.objects if o.name not in kept]
        if not self.scene.objects:
            self.close()
            raise RuntimeError(f"scene {scene.seed}/{scene.difficulty}: no reachable grasp")
        self.goal_set = self.scene.goal_set()
        self._ignore_self_contacts()
        self.reset()

    def _ignore_self_contacts(self) -> None:
        """Self-collision counts when grasps are checked (above); while the arm is driven,
        its joint limits and the posture pull keep the links apart, and testing every link
        pair would cost 60% of each physics step (82 -> 32 us)."""
        links = range(-1, self.bullet.getNumJoints(self.robot))
        for a in links:
            for b in links:
                if a < b:
                    self.bullet.setCollisionFilterPair(self.robot, self.robot, a, b, 0)

    def _add_box(self, box: Box, color) -> int:
        b = self.bullet
        quat = b.getQuaternionFromEuler([0.0, 0.0, box.yaw])
        shape = b.createCollisionShape(pybullet.GEOM_BOX, halfExtents=box.half_extents.tolist())
        visual = b.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=box.half_extents.tolist(), rgbaColor=color
        )
        return b.createMultiBody(0.0, shape, visual, box.center.tolist(), quat)

    # --- kinematics -------------------------------------------------------------------------

    def _set_joints(self, joints: np.ndarray, fingers: float = FINGER_OPEN) -> None:
        for j, q in zip(ARM_JOINTS, joints, strict=True):
            self.bullet.resetJointState(self.robot, j, float(q))
        for j in FINGER_JOINTS:
            self.bullet.resetJointState(self.robot, j, fingers)
        self._sync_guard()

    def _sync_guard(self) -> None:
        """Where the joint guard (`step_physics`) measures the next step's motion from: the
        arm's joints as PyBullet has them now (`joint_positions` answers from it)."""
        states = self.bullet.getJointStates(self.robot, ARM_JOINTS)
        self._positions = [s[0] for s in states]
        self._hand = self._grasp_point()

    def _grasp_point(self) -> tuple[float, float, float]:
        return self.bullet.getLinkState(self.robot, GRASP_LINK_INDEX, computeForwardKinematics=1)[4]

    def show(self, joints: np.ndarray, aperture: float) -> None:
        """Put the arm in a posture, as a viewer shows what another world does (no physics,
        no motors: nothing here moves on its own)."""
        self._set_joints(np.asarray(joints, dtype=float), float(aperture) / 2)

    def _solve_ik(self, position: np.ndarray, orientation: np.ndarray) -> np.ndarray | None:
        """Joint angles within limits putting the grasp point at a pose, or None.

        Damped least squares with the limits clamped at every iteration, from a few seeds
        (the start posture; the rest posture turned toward the target with the wrist at three
        angles; PyBullet's unconstrained answer clipped to the limits):
        PyBullet's own IK often answers outside the Panda's limits for sideways hands.
        """
        toward = math.atan2(position[1], position[0])
        seeds = [] if self.start_joints is None else [self.start_joints]
        for wrist in (0.0, math.pi / 2, -math.pi / 2):
            joints = REST_POSTURE.copy()
            joints[0] = toward
            joints[6] = np.clip(joints[6] + wrist, self.lower[6], self.upper[6])
            seeds.append(joints)
        self._set_joints(seeds[-1])
        free = self.bullet.calculateInverseKinematics(
            self.robot,
            GRASP_LINK_INDEX,
            position.tolist(),
            orientation.tolist(),
            maxNumIterations=200,
        )
        seeds.append(np.clip(np.array(free[:7]), self.lower, self.upper))
        for joints in seeds:
            for _ in range(100):
                self._set_joints(joints)
                pos, quat = self._link_pose()
                error = np.concatenate([position - pos, rotation_error(quat, orientation)])
                if np.linalg.norm(error[:3]) < 1e-3 and np.linalg.norm(error[3:]) < 1e-2:
                    return joints
                step = self.joint_velocities_for(error, joints, posture_gain=0.0)
                joints = np.clip(joints + step, self.lower, self.upper)
        return None

    def _link_pose(self) -> tuple[np.ndarray, np.ndarray]:
        state = self.bullet.getLinkState(
            self.robot, GRASP_LINK_INDEX, computeForwardKinematics=True
        )
        return np.array(state[4]), np.array(state[5])

    def _in_collision(self) -> bool:
        """Whether the arm (its base excepted, which stands on the table) or its own links
        come within the margin of anything."""
        for body in [self.table, *self.obstacle_ids, *self.object_ids, *self.unreachable_ids]:
            for contact in self.bullet.getClosestPoints(self.robot, body, COLLISION_MARGIN):
                if contact[3] > 0:
                    return True
        for contact in self.bullet.getContactPoints(self.robot, self.robot):
            if abs(contact[3] - contact[4]) > 1:
                return True
        return False

    def _grasp_feasible(self, grasp: Grasp) -> bool:
        joints = self._solve_ik(grasp.position, grasp.orientation)
        if joints is None or np.any(joints < self.lower + LIMIT_MARGIN):
            return False
        if np.any(joints > self.upper - LIMIT_MARGIN):
            return False
        if self._in_collision():
            return False
        pre = self._solve_ik(grasp.pregrasp, grasp.orientation)
        return pre is not None and not self._in_collision()

    def _reachable_objects(self, scene: Scene) -> tuple[SceneObject, ...]:
        """The scene's objects with only the grasps the arm can take without collision;
        objects left with no grasp are not goals (they stay in the world as clutter)."""
        kept = []
        for obj in scene.objects:
            grasps = tuple(g for g in obj.grasps if self._grasp_feasible(g))
            if grasps:
                kept.append(SceneObject(obj.box, grasps))
        if self.start_joints is None:
            raise RuntimeError(f"scene {scene.seed}: start pose unreachable")
        return tuple(kept)

    # --- episode control -------------------------------------------------------------------

    def reset(self) -> None:
        """Arm at the start pose, gripper open, at rest."""
        self._set_joints(self.start_joints)
        self.finger_target = FINGER_OPEN
        self.time = 0.0
        self._physics_time = 0.0
        self._set_motors(self.start_joints.copy(), np.zeros(len(ARM_JOINTS)))
        self._set_fingers()

    def _set_motors(self, targets: np.ndarray, velocities: np.ndarray) -> None:
        """The arm's joint targets for the next physics steps."""
        self.commanded, self.motor_velocities = targets, velocities
        # PyBullet enforces no URDF velocity; each motor's cap is set with its target, no
        # faster than its own rate (a position motor left at its joint's limit
        # runs at that limit to the next target and waits there: the hand then outruns its
        # cap); a little over, so the joints keep up, and never over the joint's limit
        caps = np.minimum(
            self.max_velocity * VELOCITY_MARGIN, np.abs(velocities) * MOTOR_OVERRUN + MOTOR_SLACK
        )
        for joint, target, velocity, cap in zip(
            ARM_JOINTS, targets.tolist(), velocities.tolist(), caps.tolist(), strict=True
        ):
            self.bullet.setJointMotorControl2(
                self.robot,
                joint,
                pybullet.POSITION_CONTROL,
                targetPosition=target,
                targetVelocity=velocity,
                maxVelocity=cap,
            )

    def _set_fingers(self) -> None:
        self.bullet.setJointMotorControlArray(
            self.robot,
            list(FINGER_JOINTS),
            pybullet.POSITION_CONTROL,
            targetPositions=[self.finger_target] * 2,
        )

    def save_state(self) -> WorldState:
        """The whole simulation now, to come back to with `restore_state`."""
        return WorldState(
            self.bullet.saveState(),
            self.commanded.copy(),
            self.motor_velocities.copy(),
            self.finger_target,
            self.time,
            self._physics_time,
        )

    def restore_state(self, state: WorldState) -> None:
        """Back to a snapshot of this world: what runs next runs as it did from there."""
        self.bullet.restoreState(state.bullet_state)
        self._sync_guard()
        self.finger_target = state.finger_target
        self.time, self._physics_time = state.time, state.physics_time
        self._set_motors(state.commanded.copy(), state.motor_velocities.copy())
        self._set_fingers()

    def forget_state(self, state: WorldState) -> None:
        """Free a snapshot's memory in PyBullet."""
        self.bullet.removeState(state.bullet_state)

    def hand(self) -> HandState:
        state = self.bullet.getLinkState(
            self.robot, GRASP_LINK_INDEX, computeLinkVelocity=1, computeForwardKinematics=True
        )
        fingers = self.bullet.getJointStates(self.robot, list(FINGER_JOINTS))
        return HandState(
            np.array(state[4]),
            np.array(state[5]),
            np.array(state[6]),
            fingers[0][0] + fingers[1][0],
        )

    def joint_positions(self) -> np.ndarray:
        """The arm's joints now: as the last physics step (or reset, or restore) left them,
        which the joint guard keeps, so they need not be read from PyBullet again."""
        return np.array(self._positions)

    def _jacobian(self, joints: np.ndarray) -> np.ndarray:
        """The grasp point's 6x7 Jacobian at `joints` (linear rows first). A control tick
        asks twice at the same joints (the rates, then the hand's speed cap), so the last
        one is kept: it depends on nothing but the positions."""
        positions = [*joints.tolist(), self.finger_target, self.finger_target]
        if self._last_jacobian is not None and self._last_jacobian[0] == positions:
            return self._last_jacobian[1]
        zeros = [0.0] * 9
        linear, angular = self.bullet.calculateJacobian(
            self.robot, GRASP_LINK_INDEX, [0.0, 0.0, 0.0], positions, zeros, zeros
        )
        jac = np.vstack([np.array(linear)[:, :7], np.array(angular)[:, :7]])
        jac.flags.writeable = False  # shared by the callers that ask at the same joints
        self._last_jacobian = (positions, jac)
        return jac

    def joint_velocities_for(
        self, twist: np.ndarray, joints: np.ndarray, posture_gain: float = POSTURE_GAIN
    ) -> np.ndarray:
        """Damped least-squares joint rates for a grasp-point twist, posture in the null space."""
        jac = self._jacobian(joints)
        square = jac @ jac.T
        damped = jac.T @ np.linalg.inv(square + DAMPED_EYE)
        rates = damped @ twist
        if posture_gain > 0:
            # The exact projector, so the posture pull cannot leak into the hand's motion:
            # I - J+ J, with J+ = J^T (J J^T)^-1 for this 6x7 Jacobian of full rank (the
            # limits keep the arm away from singular poses), cheaper than an SVD.
            null = JOINT_EYE - jac.T @ np.linalg.solve(square, jac)
            rates += null @ (posture_gain * (REST_POSTURE - joints))
        return rates

    def apply(self, twist: np.ndarray, close_gripper: bool) -> np.ndarray:
        """Run one control tick; returns the joint rates actually applied after limits."""
        rates = self.control(twist, close_gripper)
        self.time += self.control_dt
        while self._physics_time + 1e-9 < self.time:
            self.step_physics()
        return rates

    def control(
        self, twist: np.ndarray, close_gripper: bool, dt: float | None = None
    ) -> np.ndarray:
        """Set the motor targets from a grasp-point twist for the next `dt` seconds (the
        control period by default; the time since the last command, where commands come in
        bursts, so that a burst moves the arm no faster), within the joint velocity and
        position limits and the hand's speed cap; returns the joint rates to be applied."""
        twist = np.asarray(twist, dtype=float)
        if twist.shape != (6,) or not np.all(np.isfinite(twist)):
            raise ValueError(f"twist must be 6 finite numbers, got {twist.tolist()}")
        dt = self.control_dt if dt is None else dt
        self._release_leash()
        rates = self.joint_velocities_for(twist, self.commanded)
        return self._drive(self.commanded + rates * dt, close_gripper, dt)

    def control_joints(
        self,
        target: np.ndarray,
        close_gripper: bool,
        dt: float | None = None,
        aperture: float | None = None,
    ) -> np.ndarray:
        """Move toward joint positions (which must lie within the limits) for the next `dt`
        seconds (as `control`), at no more than the joints' maximum velocities and the
        hand's cap, the fingers toward `aperture` (m between them) if given, else open or
        closed; returns the joint rates that will be applied."""
        target = np.asarray(target, dtype=float)
        if target.shape != (7,) or not np.all(np.isfinite(target)):
            raise ValueError(f"joint target must be 7 finite numbers, got {target.tolist()}")
        if np.any(target < self.lower) or np.any(target > self.upper):
            raise ValueError(f"joint target outside the limits {self.lower} .. {self.upper}")
        self._release_leash()
        fingers = None if aperture is None else float(np.clip(aperture / 2, 0.0, FINGER_OPEN))
        return self._drive(target, close_gripper, self.control_dt if dt is None else dt, fingers)

    def hold(self) -> None:
        """Stop where the arm is (the deadman): targets at the measured joints, at rest."""
        self._set_motors(self.joint_positions(), np.zeros(len(ARM_JOINTS)))

    def step_physics(self) -> None:
        """One physics step, then the joint guard: where a contact (or a joint lagging its
        target) moved the arm faster than a joint's limit or the hand's cap in this step,
        the step's joint motion is scaled back onto the limits, positions and velocities,
        before anything reads them."""
        self.bullet.stepSimulation()
        self._physics_time += self.physics_dt
        states = self.bullet.getJointStates(self.robot, ARM_JOINTS)
        hand = self._grasp_point()
        # plain floats: seven joints every physics step are cheaper without numpy
        moved = [s[0] - p for s, p in zip(states, self._positions, strict=True)]
        over = max(
            max(abs(m) * c for m, c in zip(moved, self._per_step_cap, strict=True)),
            max(abs(s[1]) * c for s, c in zip(states, self._per_velocity_cap, strict=True)),
            math.dist(hand, self._hand) * self._per_hand_cap,
        )
        positions = [s[0] for s in states]
        if over > 1.0:
            positions = [p + m / over for p, m in zip(self._positions, moved, strict=True)]
            for joint, position, state in zip(ARM_JOINTS, positions, states, strict=True):
                self.bullet.resetJointState(self.robot, joint, position, state[1] / over)
            self.guarded_steps += 1
            hand = self._grasp_point()
        self._positions, self._hand = positions, hand

    @property
    def physics_time(self) -> float:
        return self._physics_time

    def resume(self, joints: np.ndarray, time: float) -> None:
        """Put the arm at joint positions, at rest (to resume a session on a new process)."""
        joints = np.clip(np.asarray(joints, dtype=float), self.lower, self.upper)
        self._set_joints(joints)
        self.commanded = joints.copy()
        self.time = self._physics_time = float(time)
        self.hold()

    def _release_leash(self) -> None:
        measured = self.joint_positions()
        drift = self.commanded - measured
        if np.max(np.abs(drift)) > LEASH:
            self.commanded = measured + np.clip(drift, -LEASH, LEASH)

    def _drive(
        self, target: np.ndarray, close_gripper: bool, dt: float, fingers: float | None = None
    ) -> np.ndarray:
        """Move the joint targets toward `target` over `dt`: no joint faster than its limit,
        the hand no faster than MAX_HAND_SPEED, every joint inside its position limits; the
        fingers toward `fingers` (each one's opening), else open or closed."""
        rates = (target - self.commanded) / dt
        over = np.max(np.abs(rates) / self.max_velocity)
        hand = float(np.linalg.norm(self._jacobian(self.commanded)[:3] @ rates))
        over = max(over, hand / (MAX_HAND_SPEED * HAND_SPEED_MARGIN))
        if over > 1.0:
            rates = rates / over
        target = np.clip(
            self.commanded + rates * dt,
            self.lower + LIMIT_MARGIN,
            self.upper - LIMIT_MARGIN,
        )
        rates = (target - self.commanded) / dt
        goal = fingers if fingers is not None else 0.0 if close_gripper else FINGER_OPEN
        step = self.finger_speed * dt
        self.finger_target += float(np.clip(goal - self.finger_target, -step, step))
        self._set_motors(target, rates)
        self._set_fingers()
        return rates

    def at_grasp(self, goal: int) -> bool:
        """Within 2 cm and 15 degrees of one of the goal's grasps."""
        hand = self.hand()
        return grasped_goal(self.goal_set, hand.position, hand.orientation) == goal

    def close(self) -> None:
        self.bullet.disconnect()


def open_world(
    seed: int,
    difficulty: str,
    min_goals: int = 3,
    gui: bool = False,
    cache: dict[tuple[int, str, int], Scene] | None = None,
    attempts: int = 20,
) -> World:
    """A world for a session's scene with at least `min_goals` reachable goals: a scene whose
    grasps the arm cannot take is redrawn from a derived seed, deterministically, at most
    `attempts` times. Asked for more goals than the kind's fewest objects, every scene drawn
    has the kind's most; more than that can never be met (ValueError, at once).

    `cache` keeps filtered scenes, so a service opening the same scene again (another user,
    another session) skips the grasp checks.
    """
    if difficulty not in OBJECT_COUNTS:
        raise ValueError(f"unknown difficulty {difficulty!r}; choose one of {tuple(OBJECT_COUNTS)}")
    fewest, most = OBJECT_COUNTS[difficulty]
    if not 1 <= min_goals <= most:
        raise ValueError(
            f"min_goals {min_goals}: a {difficulty} scene holds 1 to {most} goals at most"
        )
    key = (seed, difficulty, min_goals)
    if cache is not None and key in cache:
        return World(cache[key], gui=gui, filtered=True)
    n_objects = None if min_goals <= fewest else most
    for attempt in range(attempts):
        try:
            scene = make_scene(seed + 1_000_003 * attempt, difficulty, n_objects)
            world = World(scene, gui=gui)
        except RuntimeError:
            continue
        if len(world.scene.objects) >= min_goals:
            if cache is not None:
                cache[key] = world.scene
            return world
        world.close()
    raise RuntimeError(
        f"no {difficulty} scene with {min_goals} reachable goals in {attempts} draws near seed "
        f"{seed}: ask for fewer"
    )
