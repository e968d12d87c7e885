"""A snippet drawn as text, for `assist guess` where no window shows the robot: the table
seen from above, the objects by the numbers the prompt asks for, any obstacle, the hand's
path to where it is now, and what the gripper shows (its opening, where it points).

Plain lines of fixed width, no terminal control: the same at a terminal, in a pipe or in a
log. The view is from behind the robot: its base below the drawing, forward (+x) up, its
left (+y) to the left, so that left and right read as the person at the arm's side says.
Pure: from the scene and snippet messages (docs/protocol.md) to lines.
"""

from __future__ import annotations

import itertools

import numpy as np

from learners.legibility.observer import DOWN, OPEN

WIDTH, HEIGHT = 60, 20  # the drawing's cells, inside its frame
CELL_ASPECT = 2.0  # a terminal's character is about twice as tall as it is wide
MARGIN = 0.03  # m of table shown round what is drawn
TILTED_DEG = 5.0  # an approach axis nearer than this to straight down points down
MOVING = 0.0005  # m of opening change over the last TREND samples: closing or opening
TREND = 3
DIRECTIONS = (  # the hand's tilt, by 45-degree sector from forward (+x), anticlockwise
    "forward",
    "forward-left",
    "left",
    "back-left",
    "back",
    "back-right",
    "right",
    "forward-right",
)
START, PATH, HAND, OBJECT, OBSTACLE = "S", ".", "@", "=", "#"


def label(index: int) -> str:
    """An object's label: what the person types for it, and what the drawing shows."""
    return str(index + 1)


def sketch(scene: dict, snippet: dict | None = None) -> list[str]:
    """The scene from above with the snippet's path and lines on its hand; without a
    snippet (a motion the terminal must not give away), the scene and the start alone."""
    start = np.asarray(scene["start_position"], float)
    positions = np.empty((0, 3)) if snippet is None else np.asarray(snippet["positions"], float)
    positions = positions.reshape(-1, 3)
    boxes = [o["box"] for o in scene["objects"]]
    blocks = [*scene["obstacles"], *scene.get("unreachable", [])]  # in the way, not goals
    grid = _Grid([start[:2], *positions[:, :2], *(_corners(b) for b in boxes + blocks)])
    for box in blocks:
        grid.fill(box, OBSTACLE)
    for box in boxes:
        grid.fill(box, OBJECT)
    for a, b in itertools.pairwise(positions[:, :2]):
        grid.line(a, b, PATH)
    grid.put(start[:2], START)
    for k, box in enumerate(boxes):
        grid.write(np.asarray(box["center"][:2], float), label(k))
    if len(positions):
        grid.put(positions[-1, :2], HAND)
    legend = [f"{START} start"]
    if len(positions) > 1:
        legend.append(f"{PATH} path")
    if len(positions):
        legend.append(f"{HAND} hand now")
    legend.append(f"{label(0)}-{label(len(boxes) - 1)} objects")  # a legibility scene has 3-5
    if blocks:
        legend.append(f"{OBSTACLE} obstacle")
    lines = grid.lines()
    lines.append(
        f"Seen from above; a character is {grid.scale * 100:.1f} cm wide, "
        f"{grid.scale * CELL_ASPECT * 100:.1f} cm deep."
    )
    lines.append("  ".join(legend))
    if snippet is not None:
        lines += hand_lines(snippet, scene)
    return lines


def hand_lines(snippet: dict, scene: dict) -> list[str]:
    """Where the hand is at the snippet's stop, how open the gripper is and which way it is
    going, and where it points: what the drawing from above cannot show."""
    positions = np.asarray(snippet["positions"], float).reshape(-1, 3)
    if not len(positions):
        return ["No motion in this snippet: the hand is still at its start."]
    start_height = float(scene["start_position"][2])
    return [
        f"Hand {positions[-1, 2] * 100:.0f} cm above the table (it started at "
        f"{start_height * 100:.0f} cm).",
        f"Gripper {gripper(snippet['aperture'])}.",
        f"It {tilt(snippet, scene)}.",
    ]


def gripper(aperture: list[float]) -> str:
    """How open the gripper is at the end of `aperture` (m), and whether it is closing."""
    now = aperture[-1]
    if now >= OPEN - MOVING:
        return "wide open"
    change = now - aperture[max(0, len(aperture) - 1 - TREND)]
    trend = "closing" if change < -MOVING else "opening" if change > MOVING else "holding"
    return f"{now / OPEN:.0%} open ({now * 100:.1f} cm), {trend}"


def tilt(snippet: dict, scene: dict) -> str:
    """Where the gripper points at the snippet's end: straight down, or tilted so many
    degrees in a direction, toward the object it faces most (as the observer model reads
    the orientation cue: the approach axis against straight down,
    learners/legibility/observer.py)."""
    axis = np.asarray(snippet["approach"][-1], float)
    degrees = float(np.degrees(np.arccos(np.clip(axis @ DOWN, -1.0, 1.0))))
    if degrees < TILTED_DEG:
        return "points straight down"
    heading = np.degrees(np.arctan2(axis[1], axis[0])) % 360.0
    words = f"is tilted {degrees:.0f} deg {DIRECTIONS[round(heading / 45.0) % 8]}"
    here = np.asarray(snippet["positions"][-1], float)
    to = np.array([o["box"]["center"] for o in scene["objects"]], float) - here
    facing = (to @ (axis - DOWN)) / np.maximum(np.linalg.norm(to, axis=1), 1e-9)
    best = int(np.argmax(facing))
    return f"{words}, toward {label(best)}" if facing[best] > 0.0 else words


def _corners(box: dict) -> np.ndarray:
    """A box's four corners on the table (x, y)."""
    c, s = np.cos(box["yaw"]), np.sin(box["yaw"])
    hx, hy = box["half_extents"][:2]
    local = np.array([[hx, hy], [hx, -hy], [-hx, -hy], [-hx, hy]])
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(box["center"][:2], float)


class _Grid:
    """Cells over the table, fitted round `points` (x, y; m) with the same scale both ways
    (a row CELL_ASPECT columns deep), forward up and left to the left."""

    def __init__(self, points: list[np.ndarray]):
        xy = np.vstack(points).reshape(-1, 2)
        low, high = xy.min(axis=0) - MARGIN, xy.max(axis=0) + MARGIN
        self.scale = max((high[1] - low[1]) / WIDTH, (high[0] - low[0]) / (HEIGHT * CELL_ASPECT))
        middle = (low + high) / 2
        self.top = middle[0] + self.scale * CELL_ASPECT * HEIGHT / 2  # x at the top edge
        self.left = middle[1] + self.scale * WIDTH / 2  # y at the left edge
        self.cells = [[" "] * WIDTH for _ in range(HEIGHT)]

    def cell(self, xy: np.ndarray) -> tuple[int, int]:
        """The (row, column) of a point, clipped to the drawing."""
        row = int((self.top - xy[0]) / (self.scale * CELL_ASPECT))
        column = int((self.left - xy[1]) / self.scale)
        return min(max(row, 0), HEIGHT - 1), min(max(column, 0), WIDTH - 1)

    def put(self, xy: np.ndarray, mark: str) -> None:
        row, column = self.cell(xy)
        self.cells[row][column] = mark

    def write(self, xy: np.ndarray, text: str) -> None:
        """`text` centred on the point's cell, kept inside the drawing."""
        row, column = self.cell(xy)
        first = min(max(column - (len(text) - 1) // 2, 0), WIDTH - len(text))
        self.cells[row][first : first + len(text)] = list(text)

    def line(self, a: np.ndarray, b: np.ndarray, mark: str) -> None:
        """The cells a segment crosses, sampled finer than a cell."""
        steps = int(np.ceil(np.linalg.norm(b - a) / (self.scale / 2))) + 1
        for t in np.linspace(0.0, 1.0, steps + 1):
            self.put(a + t * (b - a), mark)

    def fill(self, box: dict, mark: str) -> None:
        """The cells whose centres lie in the box's footprint, and the one its centre is in
        (an object narrower than a cell still shows)."""
        c, s = np.cos(box["yaw"]), np.sin(box["yaw"])
        hx, hy = box["half_extents"][:2]
        center = np.asarray(box["center"][:2], float)
        rows, columns = np.mgrid[0:HEIGHT, 0:WIDTH] + 0.5
        dx = self.top - rows * self.scale * CELL_ASPECT - center[0]
        dy = self.left - columns * self.scale - center[1]
        inside = (np.abs(c * dx + s * dy) <= hx) & (np.abs(-s * dx + c * dy) <= hy)
        for row, column in zip(*np.nonzero(inside), strict=True):
            self.cells[row][column] = mark
        self.put(center, mark)

    def lines(self) -> list[str]:
        """The cells in a frame: the far side of the table at the top, the robot below."""
        far, near = " far side ", " robot "
        top = "+" + far.center(WIDTH, "-") + "+"
        bottom = "+" + near.center(WIDTH, "-") + "+"
        return [top, *("|" + "".join(row) + "|" for row in self.cells), bottom]
