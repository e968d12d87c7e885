"""`assist guess` without a window: each motion sketched in the terminal from the snippet
message (objects by the numbers the prompt asks for, the path to the hand now, the gripper's
opening and tilt), and the scene alone, with where to watch, where it cannot be drawn."""

from __future__ import annotations

import os
import re

import numpy as np

from clients.guess_prompt import PRESSED, Lines, guess_session
from clients.sketch import HEIGHT, WIDTH, gripper, sketch

START = [0.30, 0.0, 0.38]


def box(name: str, x: float, y: float, half=(0.02, 0.04, 0.05)) -> dict:
    return {
        "name": name,
        "center": [x, y, half[2]],
        "half_extents": list(half),
        "yaw": 0.0,
        "color": [0.5, 0.5, 0.5, 1.0],
    }


def scene(obstacles: tuple[dict, ...] = ()) -> dict:
    """Three objects in a row across the robot's front: object0 on its right (-y), object1
    straight ahead, object2 on its left."""
    objects = [box("object0", 0.6, -0.2), box("object1", 0.6, 0.0), box("object2", 0.6, 0.2)]
    return {
        "seed": 0,
        "difficulty": "legibility",
        "objects": [{"box": b, "grasps": []} for b in objects],
        "obstacles": list(obstacles),
        "start_position": START,
        "start_orientation": [1.0, 0.0, 0.0, 0.0],
    }


def snippet(end=(0.45, -0.1, 0.25), samples: int = 8, approach=(0.0, 0.0, -1.0), press=False):
    """A straight motion from the start to `end`, the gripper closing from wide open to
    4 cm, the hand turned to `approach` at the end."""
    positions = np.linspace(START, end, samples)
    axes = [[0.0, 0.0, -1.0]] * (samples - 1) + [list(approach)]
    return {
        "query": 7,
        "times": np.linspace(0.0, 1.2, samples).tolist(),
        "joints": [[0.0] * 7] * samples,
        "positions": positions.tolist(),
        "approach": axes[:samples],
        "aperture": np.linspace(0.08, 0.04, samples).tolist(),
        "stop_s": 1.2,
        "press": press,
    }


def where(lines: list[str], mark: str) -> list[tuple[int, int]]:
    """The (row, column) of each cell holding `mark`, in the drawing's frame."""
    return [
        (row, column)
        for row, line in enumerate(lines[1 : HEIGHT + 1])
        for column, char in enumerate(line[1:-1])
        if char == mark
    ]


def scale(lines: list[str]) -> float:
    """The metres a character spans across, as the caption says."""
    return float(re.search(r"a character is ([\d.]+) cm wide", "\n".join(lines))[1]) / 100


def test_the_drawing_is_a_fixed_frame_of_plain_text():
    lines = sketch(scene(), snippet())
    frame = lines[: HEIGHT + 2]
    assert {len(line) for line in frame} == {WIDTH + 2}
    assert frame[0].startswith("+") and "far side" in frame[0] and "robot" in frame[-1]
    assert all(line.isascii() for line in lines)


def test_objects_appear_where_they_are_labelled_as_the_prompt_numbers_them():
    lines = sketch(scene(), snippet())
    (right,), (ahead,), (left,) = (where(lines, label) for label in "123")
    (start,) = where(lines, "S")
    assert right[0] == ahead[0] == left[0] < start[0]  # one row, beyond the start
    assert left[1] < ahead[1] < right[1]  # the robot's left on the left
    assert abs(ahead[1] - start[1]) <= 1  # straight ahead of the start
    assert abs((right[1] - left[1]) * scale(lines) - 0.4) < 2 * scale(lines)  # 40 cm apart
    assert "1-3 objects" in lines[HEIGHT + 3]


def test_the_path_ends_at_the_hand_drawn_where_it_is_now():
    lines = sketch(scene(), snippet(end=(0.45, -0.1, 0.25)))
    (hand,) = where(lines, "@")
    (start,) = where(lines, "S")
    (ahead,) = where(lines, "2")
    assert ahead[0] < hand[0] < start[0]  # halfway out
    assert abs((hand[1] - start[1]) * scale(lines) - 0.1) < 2 * scale(lines)  # 10 cm right
    path = where(lines, ".")
    assert len(path) >= 5 and all(ahead[0] < r <= start[0] for r, _ in path)
    assert "Hand 25 cm above the table (it started at 38 cm)." in lines


def test_the_gripper_line_reads_its_opening_and_tilt():
    tilted = (0.0, np.sin(np.radians(25)), -np.cos(np.radians(25)))  # toward +y: the left
    lines = sketch(scene(), snippet(end=(0.45, 0.0, 0.25), approach=tilted))
    assert "Gripper 50% open (4.0 cm), closing." in lines
    assert "It is tilted 25 deg left, toward 3." in lines
    down = sketch(scene(), snippet())
    assert "It points straight down." in down
    assert gripper([0.08, 0.08]) == "wide open"
    assert gripper([0.03, 0.05]).endswith("opening")
    assert gripper([0.05, 0.05, 0.05]) == "62% open (5.0 cm), holding"


def test_an_obstacle_is_drawn_between_the_start_and_the_objects():
    wall = box("wall", 0.45, 0.0, half=(0.02, 0.15, 0.15))
    lines = sketch(scene(obstacles=(wall,)), snippet())
    rows = {r for r, _ in where(lines, "#")}
    assert rows and max(rows) < where(lines, "S")[0][0] and min(rows) > where(lines, "2")[0][0]
    assert "# obstacle" in lines[HEIGHT + 3]


def test_an_empty_path_draws_the_scene_and_says_so():
    nothing = {"times": [], "joints": [], "positions": [], "approach": [], "aperture": []}
    lines = sketch(scene(), {**snippet(), **nothing})
    assert where(lines, "S") and not where(lines, "@") and not where(lines, ".")
    assert all(where(lines, label) for label in "123")
    assert lines[-1] == "No motion in this snippet: the hand is still at its start."
    alone = sketch(scene())  # no snippet at all: the scene, no hand
    assert not where(alone, "@") and not any(line.startswith("Gripper") for line in alone)


class Client:
    """A legibility service that takes each guess and sends the next of `snippets`."""

    user, session = "alice", "s1"

    def __init__(self, snippets: list[dict]):
        self.snippets, self.guesses = snippets, []

    def guess(self, query_id, goal=None, not_sure=False, pressed_at=None) -> dict:
        self.guesses.append((goal, pressed_at))
        reply = {"model_version": len(self.guesses), "answered": len(self.guesses)}
        if self.snippets:
            return {**reply, "done": False, "snippet": self.snippets.pop(0)}
        return {**reply, "done": True}


def answer(started: dict, client: Client, typed: str, draw: bool) -> list[str]:
    """What the prompt prints for a session answered with `typed`, fed through a pipe."""
    read, write = os.pipe()
    os.write(write, typed.encode())
    os.close(write)
    said: list[str] = []
    try:
        guess_session(client, started, Lines(read), said.append, draw=draw)
    finally:
        os.close(read)
    return "\n".join(said).splitlines()


def test_without_a_window_the_prompt_sketches_each_motion():
    started = {"scene": scene(), "queries": 2, "snippet": snippet()}
    client = Client([snippet(end=(0.5, 0.1, 0.2))])
    said = answer(started, client, "1\n3\n", draw=True)
    assert [g for g, _ in client.guesses] == [0, 2]
    assert sum(line.startswith("+") and "far side" in line for line in said) == 2
    assert sum(line.startswith("|") and "@" in line for line in said) == 2
    first = said.index("Motion 1 of 2 (1.2 s).")
    assert said[first + 1].startswith("+") and "Gripper 50% open (4.0 cm), closing." in said
    assert not any("far side" in line for line in answer(started, Client([]), "1\n", False))


def test_a_press_session_shows_the_scene_once_and_where_to_watch():
    """Press when sure: the whole motion would give its end away, so the terminal draws the
    scene and the start alone, once, and names the ways to watch the robot."""
    started = {"scene": scene(), "queries": 2, "snippet": snippet(press=True)}
    client = Client([snippet(press=True)])
    said = answer(started, client, "\n1\n\n2\n", draw=True)
    assert [g for g, _ in client.guesses] == [0, 1]
    assert sum("far side" in line for line in said) == 1
    assert not any(line.startswith("|") and "@" in line for line in said)
    assert all(line in said for line in PRESSED)
    assert "  assist view --user alice --session s1" in said and any(
        "assist ui" in line for line in said
    )
