"""The PyBullet world: a table, a Panda and a scene, driven by end-effector twists.

One physics client per World (DIRECT unless `gui=True`). A twist is turned into joint
velocities by damped least squares on the grasp point's Jacobian, with a null-space pull
toward a comfortable posture; a joint target into velocities toward it. Those are what the
arm is asked for: at every physics step a rate limiter (learners/motion/limits.py) moves the
motors' targets toward them within the datasheet's joint position, velocity, acceleration
and jerk limits (sim/panda.py), which PyBullet itself does not know, and the joint guard
holds what the physics does past them. Physics runs at 240 Hz under a 100 Hz control tick.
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
from learners.motion.limits import RateLimiter, stopping_speed
from learners.motion.projection import ProjectionError, project
from protocols.pacing import PHYSICS_HZ
from sim.panda import DATASHEET_HAND_ACCELERATION, REST_POSTURE, panda_limits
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
# Rates are planned to this share of the hand's cap: the rate limiter's acceleration limits
# bend the joints' path for a few steps where the command turns (the hand's speed stays
# between the old and the new one's, to first order in the Jacobian's change)
HAND_SPEED_MARGIN = 0.85
# What the limiter cannot hold, the joint guard does (`World.step_physics`): commands that
# drive the arm into the table, whose contact flings a joint past its limit for a few
# physics steps (measured before the guard: 0-19 windows in 3,600 of extreme input, up to
# 2.1x), and joints that lag their targets (the physics solver's residue) and carry the hand
# past its cap. The guard holds the hand a little under the cap: scaling a step's joint
# motion scales the hand's only to first order.
GUARD_MARGIN = 0.99
SOLVER_ITERATIONS = 200
LEASH = 0.05
# The arm keeps clear of the table, the obstacles and the objects: no point of it (its base
# and first link excepted, which stand on the table) approaches one faster than the rate
# limiter could stop it CLEARANCE away (`World._keep_clear`), so a command into contact
# slows the arm to rest beside what it would hit, with no impact (the datasheet's
# accelerations hold) and free to slide along it. CLEARANCE is under COLLISION_MARGIN, so
# every grasp kept as feasible can be reached.
CLEARANCE = 0.002  # m
WATCH = 0.25  # m: the points of the arm this near a watched body are kept from it
# The bodies within NEAR are looked for every WATCH_EVERY_S: NEAR - WATCH is more than a
# point of the arm travels in that time (the elbow at full speed: ~1.5 m/s)
NEAR = 0.4  # m
WATCH_EVERY_S = 0.1
# the approach allowed: room / (CLEAR_HORIZON t_stop + the cuts' age + dt), where t_stop is
# the time the limiter's brake needs from the velocity now (a brake along a line takes the
# approach down at speed / t_stop: 1 would just keep up; 1.5 leaves room for the limiter's
# lag); the cuts are worked out again once a control period has passed
CLEAR_HORIZON = 1.5
APPROACH_ROUNDING = 1e-4  # m/s: an approach this far past the allowed is the projections' rounding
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
    motor_accelerations: np.ndarray
    desired: np.ndarray
    joint_target: np.ndarray | None
    finger_target: float
    time: float
    physics_time: float


class World:
    """A Panda at a table with a scene's objects, stepped by twist commands."""

    def __init__(
        self,
        scene: Scene,
        gui: bool = False,
        physics_hz: float = PHYSICS_HZ,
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
        # the solver's iterations: at PyBullet's 50, its residue made the joints' measured
        # accelerations pass the limiter's by up to 1.36x (38 of 730,000 windows of the
        # demo's episodes), at 100 by up to 1.04x (2); at SOLVER_ITERATIONS none did, and
        # the episodes took no longer measurably
        self.bullet.setPhysicsEngineParameter(numSolverIterations=SOLVER_ITERATIONS)
        self.table = self._add_box(TABLE, TABLE.color)
        # the tighter of the URDF's limits and the datasheet's (sim/panda.py)
        self.limits = panda_limits()
        self.lower, self.upper = self.limits.lower, self.limits.upper
        self.max_velocity = self.limits.velocity
        self.limiter = RateLimiter(self.limits, LIMIT_MARGIN, DATASHEET_HAND_ACCELERATION)
        self.desired = np.zeros(len(ARM_JOINTS))  # the joint velocities asked for
        self.joint_target: np.ndarray | None = None  # or the joints asked for
        self.limit_stops = 0  # steps at which the limiter stopped a joint at its limit
        # the joint guard's limits, as reciprocals (it runs every physics step)
        self._per_velocity_cap = (1.0 / self.max_velocity).tolist()
        self._per_step_cap = (1.0 / (self.max_velocity * self.physics_dt)).tolist()
        self._per_hand_cap = 1.0 / (MAX_HAND_SPEED * GUARD_MARGIN * self.physics_dt)
        self._lower, self._upper = self.lower.tolist(), self.upper.tolist()
        # the hand's Jacobian where the last command was worked out (for the limiter)
        self._hand_jacobian = np.zeros((6, len(ARM_JOINTS)))
        self.finger_speed = self.bullet.getJointInfo(self.robot, FINGER_JOINTS[0])[11]
        self.obstacle_ids = [self._add_box(b, b.color) for b in scene.obstacles]
        self.object_ids = [self._add_box(o.box, o.box.color) for o in scene.objects]
        self.unreachable_ids = [self._add_box(b, b.color) for b in scene.unreachable]
        self.finger_target = FINGER_OPEN
        self.guarded_steps = 0  # physics steps the joint guard scaled back (for stats)
        # the bodies `_keep_clear` minds, looked for at physics time `_watched_at`; the
        # approaches it cuts: (the point's approach per joint velocity, the approach
        # allowed), found at `_cuts_at`
        self._near: list[int] = []
        self._cuts: list[tuple[np.ndarray, float]] = []
        self._cleared: np.ndarray | None = None
        self._look_again()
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
        self._solid = [self.table, *self.obstacle_ids, *self.object_ids, *self.unreachable_ids]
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
        self._look_again()
        self.limiter.reset(self.start_joints)
        self._ask(np.zeros(len(ARM_JOINTS)))
        self._set_motors()
        self._set_fingers()

    @property
    def commanded(self) -> np.ndarray:
        """The motors' joint targets: where the rate limiter has the arm now."""
        return self.limiter.q

    @property
    def motor_velocities(self) -> np.ndarray:
        return self.limiter.v

    def _ask(self, velocities: np.ndarray, target: np.ndarray | None = None) -> None:
        """What the rate limiter follows from the next physics step: joint velocities, or
        (`target`) the velocities toward those joints, worked out at every step."""
        self.desired, self.joint_target = velocities, target
        self._cleared = None  # `_keep_clear`'s answer to the ask, once it is worked out

    def _set_motors(self) -> None:
        """The motors to land the joints on the rate limiter's positions at the next step."""
        speeds = (self.limiter.q - np.array(self._positions)) / self.physics_dt
        self.bullet.setJointMotorControlArray(
            self.robot,
            list(ARM_JOINTS),
            pybullet.VELOCITY_CONTROL,
            targetVelocities=speeds.tolist(),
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
            self.limiter.q.copy(),
            self.limiter.v.copy(),
            self.limiter.a.copy(),
            self.desired.copy(),
            None if self.joint_target is None else self.joint_target.copy(),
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
        self._look_again()
        self.limiter.restore(state.commanded, state.motor_velocities, state.motor_accelerations)
        target = None if state.joint_target is None else state.joint_target.copy()
        self._ask(state.desired.copy(), target)
        self._set_motors()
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
        """Ask for a grasp-point twist from the next physics step on, within the joint
        velocity limits and the hand's speed cap (the rate limiter then holds the rest);
        `dt`: how long the fingers move (the control period by default; the time since the
        last command, where commands come in bursts, so that a burst moves them no faster).
        Returns the joint velocities asked for."""
        twist = np.asarray(twist, dtype=float)
        if twist.shape != (6,) or not np.all(np.isfinite(twist)):
            raise ValueError(f"twist must be 6 finite numbers, got {twist.tolist()}")
        self._release_leash()
        self._hand_jacobian = self._jacobian(self.commanded)
        rates = self._within_caps(self.joint_velocities_for(twist, self.commanded))
        self._ask(rates)
        self._move_fingers(close_gripper, None, self.control_dt if dt is None else dt)
        return rates

    def control_joints(
        self,
        target: np.ndarray,
        close_gripper: bool,
        dt: float | None = None,
        aperture: float | None = None,
    ) -> np.ndarray:
        """Move toward joint positions (which must lie within the limits) from the next
        physics step on, at no more than the joints' limits and the hand's cap, slowing to
        stop there; the fingers toward `aperture` (m between them) if given, else open or
        closed, for `dt` (as `control`). Returns the joint velocities asked for now."""
        target = np.asarray(target, dtype=float)
        if target.shape != (7,) or not np.all(np.isfinite(target)):
            raise ValueError(f"joint target must be 7 finite numbers, got {target.tolist()}")
        if np.any(target < self.lower) or np.any(target > self.upper):
            raise ValueError(f"joint target outside the limits {self.lower} .. {self.upper}")
        self._release_leash()
        self._hand_jacobian = self._jacobian(self.commanded)
        self._ask(np.zeros(len(ARM_JOINTS)), target)
        fingers = None if aperture is None else float(np.clip(aperture / 2, 0.0, FINGER_OPEN))
        self._move_fingers(close_gripper, fingers, self.control_dt if dt is None else dt)
        return self._toward(target)

    def hold(self) -> None:
        """Stop (the deadman): no motion asked for, so the rate limiter brakes the arm to
        rest within its deceleration and jerk limits."""
        self._ask(np.zeros(len(ARM_JOINTS)))

    def _within_caps(self, rates: np.ndarray) -> np.ndarray:
        """Joint velocities scaled down, all together, to the joints' limits and the hand's
        planned share of its cap."""
        over = max(
            float(np.max(np.abs(rates) / self.max_velocity)),
            float(np.linalg.norm(self._hand_jacobian[:3] @ rates))
            / (MAX_HAND_SPEED * HAND_SPEED_MARGIN),
        )
        return rates / over if over > 1.0 else rates

    def _toward(self, target: np.ndarray) -> np.ndarray:
        """The joint velocities toward `target` now: each joint there within a control
        period if it can be, no faster than it can stop at the target."""
        error = target - self.limiter.q
        size = np.abs(error)
        speed = np.minimum(
            size / self.control_dt, stopping_speed(size, self.limiter.brake, self.physics_dt)
        )
        return self._within_caps(np.sign(error) * speed)

    def step_physics(self) -> None:
        """The rate limiter's step, one physics step, then the joint guard: where a contact
        (or a joint lagging its target) moved the arm faster than a joint's limit or the
        hand's cap in this step, the step's joint motion is scaled back onto the limits, and
        a joint pushed past a position limit is put back at it, before anything reads them."""
        if self.joint_target is not None:
            self.desired = self._toward(self.joint_target)
        if self._physics_time - self._watched_at >= WATCH_EVERY_S - 1e-9:
            self._watch()
        if self._near and self._physics_time - self._cuts_at >= self.control_dt - 1e-9:
            self._find_cuts()
        if not self._cuts:
            desired = self.desired
        elif self._cleared is not None and self.joint_target is None:
            desired = self._cleared  # the same ask under the same cuts
        else:
            desired = self._cleared = self._keep_clear(self.desired)
        if not self.limiter.step(desired, self.physics_dt, self._hand_jacobian):
            self.limit_stops += 1
        self._set_motors()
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
        velocities = [s[1] for s in states]
        if over > 1.0:
            positions = [p + m / over for p, m in zip(self._positions, moved, strict=True)]
            velocities = [v / over for v in velocities]
            self.guarded_steps += 1
        outside = [
            not lo <= p <= hi for p, lo, hi in zip(positions, self._lower, self._upper, strict=True)
        ]
        if any(outside):
            positions = [
                min(max(p, lo), hi)
                for p, lo, hi in zip(positions, self._lower, self._upper, strict=True)
            ]
            velocities = [0.0 if o else v for v, o in zip(velocities, outside, strict=True)]
            self.limit_stops += 1
        if over > 1.0 or any(outside):
            for joint, position, velocity in zip(ARM_JOINTS, positions, velocities, strict=True):
                self.bullet.resetJointState(self.robot, joint, position, velocity)
            hand = self._grasp_point()
        self._positions, self._hand = positions, hand

    @property
    def physics_time(self) -> float:
        return self._physics_time

    def resume(self, joints: np.ndarray, time: float) -> None:
        """Put the arm at joint positions, at rest (to resume a session on a new process)."""
        joints = np.clip(np.asarray(joints, dtype=float), self.lower, self.upper)
        self._set_joints(joints)
        self.limiter.reset(joints)
        self.time = self._physics_time = float(time)
        self._look_again()
        self.hold()
        self._set_motors()

    def _release_leash(self) -> None:
        """Where the arm is held back (a contact), its targets no further than LEASH ahead."""
        measured = self.joint_positions()
        drift = self.limiter.q - measured
        if np.max(np.abs(drift)) > LEASH:
            self.limiter.q = measured + np.clip(drift, -LEASH, LEASH)

    def _look_again(self) -> None:
        """Forget what is near (the arm was moved): the next physics step looks afresh."""
        self._near, self._cuts, self._cleared = [], [], None
        self._watched_at = self._cuts_at = -math.inf

    def _watch(self) -> None:
        """The bodies the arm is near: the ones `_keep_clear` minds until the next look."""
        self._watched_at = self._physics_time
        self._near = [
            body
            for body in self._solid
            if any(c[3] > 0 for c in self.bullet.getClosestPoints(self.robot, body, NEAR))
        ]
        if not self._near:
            self._cuts = []

    def _find_cuts(self) -> None:
        """For each point of the arm within WATCH of a watched body, its approach toward the
        body per joint velocity and the approach allowed: the speed from which the limiter
        still stops CLEARANCE away (CLEAR_HORIZON), with room for the cuts' age."""
        limiter = self.limiter
        stop_s = max(
            float(np.max(np.abs(limiter.v) / limiter.acceleration)),
            float(np.linalg.norm(self._hand_jacobian[:3] @ limiter.v))
            / limiter.hand_acceleration[0],
        )
        horizon = CLEAR_HORIZON * stop_s + self.control_dt + self.physics_dt
        points = [
            contact
            for body in self._near
            for contact in self.bullet.getClosestPoints(self.robot, body, WATCH)
            if contact[3] > 0
        ]
        links = sorted({contact[3] for contact in points})
        positions = [*self._positions, self.finger_target, self.finger_target]
        zeros = [0.0] * len(positions)
        frames = {}  # link -> its frame's origin, linear and angular Jacobians
        for link, state in zip(links, self.bullet.getLinkStates(self.robot, links), strict=True):
            # at the link's URDF frame: calculateJacobian's point is in that frame
            # (measured: not the centre of mass frame its documentation names)
            linear, angular = self.bullet.calculateJacobian(
                self.robot, link, [0.0, 0.0, 0.0], positions, zeros, zeros
            )
            frames[link] = (
                state[4],
                np.array(linear)[:, : len(ARM_JOINTS)],
                np.array(angular)[:, : len(ARM_JOINTS)],
            )
        cuts = []
        for contact in points:
            origin, linear, angular = frames[contact[3]]
            # the point's speed toward the body, per joint velocity: minus its velocity
            # (the frame's, plus w x r, r from the frame's origin) along the normal n;
            # n . (w x r) = w . (r x n)
            n = contact[7]
            rx, ry, rz = (p - o for p, o in zip(contact[5], origin, strict=True))
            r_x_n = (ry * n[2] - rz * n[1], rz * n[0] - rx * n[2], rx * n[1] - ry * n[0])
            toward = -(np.asarray(n) @ linear + np.asarray(r_x_n) @ angular)
            cuts.append((toward, max(contact[8] - CLEARANCE, 0.0) / horizon))
        self._cuts, self._cuts_at = cuts, self._physics_time

    def _keep_clear(self, desired: np.ndarray) -> np.ndarray:
        """The nearest joint velocities to the desired that keep each approach `_find_cuts`
        found within its allowance and each joint within its stopping bounds
        (learners/motion/limits.py): the exact projection (learners/motion/projection.py),
        so that the arm slides along what it is against, two points on one face included.
        Past rounding, what is left over scales the whole down (at rest, nothing approaches)."""
        limiter, cuts = self.limiter, self._cuts
        down, up = limiter.stopping_bounds(self.physics_dt)
        normals = np.array([toward for toward, _ in cuts])
        allowed = np.array([allowance for _, allowance in cuts])
        try:
            out = project(desired, normals, allowed, -down, up)
        except ProjectionError:
            out = np.zeros_like(desired)
        scale = min(
            [1.0]
            + [
                allowance / a
                for toward, allowance in cuts
                if (a := float(toward @ out)) > allowance + APPROACH_ROUNDING
            ]
        )
        return self._within_caps(out * scale)

    def _move_fingers(self, close_gripper: bool, fingers: float | None, dt: float) -> None:
        """The fingers toward `fingers` (each one's opening), else open or closed, for `dt`."""
        goal = fingers if fingers is not None else 0.0 if close_gripper else FINGER_OPEN
        step = self.finger_speed * dt
        self.finger_target += float(np.clip(goal - self.finger_target, -step, step))
        self._set_fingers()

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
