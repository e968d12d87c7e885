"""The viewer on a virtual screen (Xvfb): a PyBullet window that follows a live session,
and `assist drive --gui` opening it for the driver's session. With ASSIST_DOCS_IMG set, the
screenshot is also written to docs/img/drive_gui.png (that is how the one there was made)."""

from __future__ import annotations

import os
import pty
import select
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from clients.session import SessionClient
from protocols.messages import SessionOptions
from protocols.teleop import UserInput

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def display():
    """A virtual X screen for the length of the module (Xvfb; .ci/run installs it)."""
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb; .ci/run does)")
    read, write = os.pipe()
    xvfb = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
        pass_fds=(write,),
        stderr=subprocess.DEVNULL,
    )
    os.close(write)
    try:
        said = b""
        while not said.endswith(b"\n"):  # read it whole: Xvfb dies if its write fails
            chunk = os.read(read, 16)
            assert chunk, "Xvfb ended before saying its display"
            said += chunk
        wait_for_x(f":{said.decode().strip()}")
        yield f":{said.decode().strip()}"
    finally:
        os.close(read)
        xvfb.terminate()
        xvfb.wait(timeout=5)


def wait_for_x(display: str, timeout: float = 20.0) -> None:
    """Until a client can open the display: Xvfb says its number a moment before it takes
    clients, and a PyBullet window that cannot connect ends its process."""
    import ctypes

    xlib = ctypes.CDLL("libX11.so.6")
    xlib.XOpenDisplay.restype = ctypes.c_void_p
    xlib.XCloseDisplay.argtypes = [ctypes.c_void_p]
    deadline = time.monotonic() + timeout
    while (handle := xlib.XOpenDisplay(display.encode())) is None:
        assert time.monotonic() < deadline, f"X display {display} never took a client"
        time.sleep(0.05)
    xlib.XCloseDisplay(handle)


def flags(services) -> list[str]:
    return [a for e in services.client_endpoints() for a in ("-e", e)]


def test_the_viewer_shows_the_arm_and_the_objects_of_a_live_session(
    services, zsession, display, tmp_path
):
    client = SessionClient.start(zsession, "vera", SessionOptions(seed=2, difficulty="hard"))
    try:
        for _ in range(60):  # the arm moves off its start pose
            client.send(UserInput(np.array([0.1, 0.05, -0.05]), np.zeros(3)))
            time.sleep(0.01)
        shot = tmp_path / "view.png"
        command = ["view", "--user", client.user, "--session", client.session]
        command += ["--screenshot", str(shot), "--once"]
        result = subprocess.run(
            [sys.executable, "-m", "cli", *command, *flags(services)],
            env={**os.environ, "DISPLAY": display},
            capture_output=True,
            text=True,
            timeout=120,
            cwd=ROOT,
        )
        assert result.returncode == 0, result.stderr[-2000:]
    finally:
        client.end()
        client.close()
    image = assert_objects_shown(shot, client.started["scene"])
    gray = (np.abs(image - image.mean(axis=2, keepdims=True)).max(axis=2) < 0.03) & (
        image.mean(axis=2) > 0.6
    )
    assert gray.sum() > 2000  # the arm (light grey links)
    if os.environ.get("ASSIST_DOCS_IMG"):
        shutil.copy(shot, ROOT / "docs" / "img" / "drive_gui.png")


def assert_objects_shown(shot: Path, scene: dict) -> np.ndarray:
    """Every object of the scene in the screenshot, in its colour; the image."""
    import matplotlib.pyplot as plt

    image = plt.imread(shot)[..., :3]
    assert image.shape == (640, 960, 3)
    brightness = image.sum(axis=2)
    chroma = image / (brightness[..., None] + 1e-9)  # colour without the shading
    for box in (o["box"] for o in scene["objects"]):
        rgb = np.array(box["color"][:3])
        near = (np.abs(chroma - rgb / rgb.sum()).max(axis=2) < 0.04) & (brightness > 0.2)
        assert near.sum() > 300, box["color"]
    return image


def test_drive_gui_opens_the_viewer_on_its_own_session(services, display):
    pid, fd = pty.fork()
    if pid == 0:  # the child: assist drive in a terminal, on the virtual screen
        os.environ.update(DISPLAY=display, TERM="xterm")
        os.chdir(ROOT)
        command = ["drive", "--user", "wendy", "--gui", *flags(services)]
        os.execv(sys.executable, [sys.executable, "-m", "cli", *command])
    screen = b""
    viewers: list[str] = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not viewers:
        if select.select([fd], [], [], 0.2)[0]:
            screen += os.read(fd, 65536)
        viewers = [c for c in children_of(pid) if " view --user wendy " in c]
    os.write(fd, b"q")
    _, status = os.waitpid(pid, 0)
    assert viewers, screen.decode(errors="replace")[-1500:]
    assert os.waitstatus_to_exitcode(status) == 0
    assert not [c for c in children_of(pid) if " view --user wendy " in c]  # stopped with the drive


def children_of(pid: int) -> list[str]:
    """The command lines of a process's children."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) == pid:
                cmdline = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ")
                out.append(cmdline.decode(errors="replace"))
        except (OSError, IndexError, ValueError):
            continue
    return out


def test_guess_gui_shows_the_robot_playing_the_snippets(services, zsession, display, tmp_path):
    """A guessing session's world on the robot, in the viewer (no belief there: the objects
    are numbered as `assist guess` asks for them); `assist guess --gui` opens that viewer
    and closes it when the person quits."""
    from clients.guesser import GuessingClient

    client = GuessingClient(zsession, "gwyn", "look")
    started = client.start(seed=0, queries=3, play=True)
    shot = tmp_path / "guess.png"
    command = ["view", "--user", "gwyn", "--session", "look", "--screenshot", str(shot), "--once"]
    deadline = time.monotonic() + 60
    while True:  # the robot builds the world first
        result = subprocess.run(
            [sys.executable, "-m", "cli", *command, *flags(services)],
            env={**os.environ, "DISPLAY": display},
            capture_output=True,
            text=True,
            timeout=120,
            cwd=ROOT,
        )
        if result.returncode == 0 or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    assert result.returncode == 0, result.stderr[-2000:]
    assert_objects_shown(shot, started["scene"])
    guess = subprocess.Popen(
        [sys.executable, "-m", "cli", "guess", "--user", "gwyn", "--gui", *flags(services)],
        env={**os.environ, "DISPLAY": display},
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=ROOT,
    )
    viewers: list[str] = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not viewers and guess.poll() is None:
        viewers = [c for c in children_of(guess.pid) if " view --user gwyn " in c]
        time.sleep(0.2)
    out, err = guess.communicate(b"q\n", timeout=60)
    assert viewers, (out + err).decode(errors="replace")[-1500:]
    assert guess.returncode == 0 and b"Stopped" in out
