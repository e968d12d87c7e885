"""A window on a running session: the session's scene in a PyBullet GUI, the arm posed from
each state the robot service publishes, and the robot's belief over the goals written above
each object (`assist view`, and `assist drive --gui` for the driver's own session).

A viewer, not a second simulation: it steps no physics and sends nothing; it reads the
scene from the robot's `<user>/<session>/scene` and follows `state` and `belief`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import zenoh

from learners.base.scene import Scene
from protocols import keys
from protocols.messages import BELIEF, SCENE_REPLY, STATE
from protocols.pacing import CycleTimer
from protocols.schema import ProtocolError
from services.bus import query

FRAME_HZ = 30.0
CAMERA = {"distance": 1.55, "yaw": 58.0, "pitch": -30.0, "target": (0.35, 0.0, 0.28)}
SCREENSHOT_SIZE = (960, 640)


class Viewer:
    """The window and what it shows."""

    def __init__(self, zsession: zenoh.Session, user: str, session: str):
        from sim.world import World

        reply = query(zsession, keys.session_key(user, session, "scene"), b"", SCENE_REPLY)
        self.scene = Scene.from_dict(reply["scene"])
        self.world = World(self.scene, gui=True, filtered=True)
        bullet = self.world.bullet
        bullet.configureDebugVisualizer(bullet.COV_ENABLE_GUI, 0)
        bullet.resetDebugVisualizerCamera(
            CAMERA["distance"], CAMERA["yaw"], CAMERA["pitch"], CAMERA["target"]
        )
        self.labels: dict[int, int] = {}
        self._label({"posterior": [None] * len(self.scene.objects), "predicted": -1})
        self.states = zsession.declare_subscriber(
            keys.session_key(user, session, "state"), zenoh.handlers.RingChannel(1)
        )
        self.beliefs = zsession.declare_subscriber(
            keys.session_key(user, session, "belief"), zenoh.handlers.RingChannel(1)
        )
        self.shown = 0  # states shown so far

    def update(self) -> None:
        """The newest state and belief, if new ones came."""
        sample = self.states.try_recv()
        if sample is not None:
            try:
                state = STATE.parse(sample.payload.to_bytes())
            except ProtocolError:
                return
            self.world.show(np.array(state["joints"]), state["aperture"])
            self.shown += 1
        sample = self.beliefs.try_recv()
        if sample is not None:
            try:
                self._label(BELIEF.parse(sample.payload.to_bytes()))
            except ProtocolError:
                return

    def _label(self, belief: dict) -> None:
        """Each goal's number (what `assist guess` asks for) and probability above its
        object, the predicted one in red."""
        bullet = self.world.bullet
        for k, (obj, p) in enumerate(zip(self.scene.objects, belief["posterior"], strict=False)):
            top = obj.box.center + np.array([0.0, 0.0, obj.box.half_extents[2] + 0.04])
            color = (0.8, 0.1, 0.1) if k == belief["predicted"] else (0.1, 0.1, 0.1)
            text = f"{k + 1} {obj.name}" + ("" if p is None else f" {p:.2f}")
            self.labels[k] = bullet.addUserDebugText(
                text,
                top.tolist(),
                textColorRGB=color,
                textSize=1.2,
                replaceItemUniqueId=self.labels.get(k, -1),
            )

    def screenshot(self, path: Path) -> Path:
        """What the window shows, from its camera, as a PNG."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        bullet = self.world.bullet
        width, height = SCREENSHOT_SIZE
        view = bullet.computeViewMatrixFromYawPitchRoll(
            CAMERA["target"], CAMERA["distance"], CAMERA["yaw"], CAMERA["pitch"], 0.0, 2
        )
        projection = bullet.computeProjectionMatrixFOV(55.0, width / height, 0.05, 5.0)
        _, _, rgba, _, _ = bullet.getCameraImage(
            width, height, view, projection, renderer=bullet.ER_BULLET_HARDWARE_OPENGL
        )
        image = np.reshape(np.asarray(rgba, dtype=np.uint8), (height, width, 4))[..., :3]
        path.parent.mkdir(parents=True, exist_ok=True)
        plt.imsave(path, image)
        return path

    def close(self) -> None:
        self.states.undeclare()
        self.beliefs.undeclare()
        self.world.close()


def watch(
    zsession: zenoh.Session,
    user: str,
    session: str,
    screenshot: Path | None = None,
    once: bool = False,
) -> None:
    """Show the session until Ctrl-C (`assist drive` stops its viewer when it ends); with
    `screenshot`, save one once the first state is shown (and with `once`, stop there)."""
    viewer = Viewer(zsession, user, session)
    timer = CycleTimer(1.0 / FRAME_HZ)
    started = time.monotonic()
    try:
        while True:
            timer.wait()
            viewer.update()
            if screenshot is not None and viewer.shown and time.monotonic() - started > 0.5:
                print(f"screenshot: {viewer.screenshot(screenshot)}", flush=True)
                screenshot = None
                if once:
                    return
    finally:
        viewer.close()
