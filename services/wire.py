"""Conversions between the sim's objects and v1 message bodies (protocols/messages.py)."""

from __future__ import annotations

import numpy as np

from learners.goals import Grasp
from sim.scenes import Box, Scene, SceneObject


def _box(box: Box) -> dict:
    return {
        "name": box.name,
        "center": box.center.tolist(),
        "half_extents": box.half_extents.tolist(),
        "yaw": float(box.yaw),
        "color": [float(c) for c in box.color],
    }


def _grasp(grasp: Grasp) -> dict:
    return {
        "position": grasp.position.tolist(),
        "orientation": grasp.orientation.tolist(),
        "approach": grasp.approach.tolist(),
    }


def scene_to_message(scene: Scene) -> dict:
    return {
        "seed": int(scene.seed),
        "difficulty": scene.difficulty,
        "objects": [
            {"box": _box(o.box), "grasps": [_grasp(g) for g in o.grasps]} for o in scene.objects
        ],
        "obstacles": [_box(b) for b in scene.obstacles],
        "unreachable": [_box(b) for b in scene.unreachable],
        "start_position": np.asarray(scene.start_position).tolist(),
        "start_orientation": np.asarray(scene.start_orientation).tolist(),
    }


def _box_from(message: dict) -> Box:
    return Box(
        message["name"],
        np.array(message["center"]),
        np.array(message["half_extents"]),
        float(message["yaw"]),
        tuple(message["color"]),
    )


def scene_from_message(message: dict) -> Scene:
    """The Scene a validated scene body describes (objects keep only their feasible grasps)."""
    objects = tuple(
        SceneObject(
            _box_from(o["box"]),
            tuple(
                Grasp(np.array(g["position"]), np.array(g["orientation"]), np.array(g["approach"]))
                for g in o["grasps"]
            ),
        )
        for o in message["objects"]
    )
    return Scene(
        int(message["seed"]),
        message["difficulty"],
        objects,
        tuple(_box_from(b) for b in message["obstacles"]),
        np.array(message["start_position"]),
        np.array(message["start_orientation"]),
        tuple(_box_from(b) for b in message["unreachable"]),
    )


def world_state(world, episode: int, tick: int, holding: bool, clock: str) -> dict:
    """A state body from a sim.world.World: what every client sees of the arm."""
    hand = world.hand()
    return {
        "episode": episode,
        "tick": tick,
        "time": float(world.time),
        "joints": world.joint_positions().tolist(),
        "position": hand.position.tolist(),
        "orientation": hand.orientation.tolist(),
        "linear_velocity": hand.linear_velocity.tolist(),
        "aperture": float(hand.aperture),
        "holding": holding,
        "clock": clock,
    }
