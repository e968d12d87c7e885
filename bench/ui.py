"""assist bench ui: from a key press in the browser page to the command accepted in the robot.

Debian's headless Chromium (Playwright) opens `--pages` participant pages of `assist ui`,
each its own user and real-clock session on services of the bench's own, and holds keys on
all of them at once: w, a, s, d in turn, a second each, so every arm moves in small squares.
Each input leaves the page's worker stamped with the key event's time (the first of a
press) or its send time (the 100 Hz repeats while the key is held); the robot records, per
command, when it was accepted (docs/protocol.md, stats: `accepted_ms`). The baseline, in the
same run on the same services: the bare Python client of `assist bench latency` at 100 Hz.
`lost`: inputs the pages sent that the robot never got as commands.

The baseline, `bare`, is the bare client alone on the same services just before the pages
open: the latency a Python client gets from them. `bare_beside` is the same client driving
a session of its own while the pages' keys are held, on the same loaded host: what a Python
client gets in the pages' conditions (with `--beside`: a session more, which loads the
services more, so the pages' own figures are then not those of a run without it).

Where the time goes: `hops` splits the inputs' path at the server (from the stamp to the
server reading the frame, then the server's own work up to its put; the rest, up to the
robot's acceptance, is Zenoh and the robot), and `cpu_cores` says which processes used the
host's cores while the keys were held.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.request

from bench.common import percentiles, robot_stats
from bench.cpu import CpuWindow
from bench.latency import measure_session
from cli.args import integer
from services.bus import zenoh_config
from services.registry import SESSION_SERVICES
from services.supervisor import Supervisor

KEYS = ("w", "a", "s", "d")  # forward, left, back, right: small squares
HOLD_S = 1.0
WARMUP_S = 2.0  # the pages' first inputs (meshes still loading) are not counted


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--pages", type=integer(1, 16), default=4, help="participant pages at once (4)"
    )
    parser.add_argument(
        "--seconds", type=integer(4, 600), default=16, help="seconds of keys held (16)"
    )
    parser.add_argument(
        "--fps",
        type=integer(0, 120),
        default=None,
        help="cap the pages' 3D view at this many frames a second (default: the page's own, "
        "30; 0: drawn once), to see what drawing costs",
    )
    parser.add_argument(
        "--beside",
        action="store_true",
        help="also run the bare client while the pages drive (bare_beside; one session more)",
    )


def main(options: argparse.Namespace) -> dict:
    return run(options.pages, options.seconds, options.verbose, options.fps, options.beside)


class _UiProcess:
    """`assist ui` in a process of its own on the services' endpoints, as a lab runs it (in
    this process it would share the GIL with the browser's driver)."""

    def __init__(self, endpoints: list[str]):
        command = [sys.executable, "-m", "cli", "ui", "--port", "0"]
        for endpoint in endpoints:
            command += ["-e", endpoint]
        self.proc = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline() if self.proc.stdout else ""
        if not line.startswith("participants: "):
            self.stop()
            raise RuntimeError(f"assist ui did not start: {line!r}")
        self.url = line.split()[1].split("?")[0]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _group(services: Supervisor, server: _UiProcess):
    """A process's group in `cpu_cores`: the bench, the UI server, each service, the browser's
    page renderers, its GPU process (software GL here) and the rest of it."""
    named = {proc.pid: name for name, proc in services.procs.items()}
    named[server.proc.pid] = "ui_server"
    named[os.getpid()] = "bench"

    def group(pid: int, command: str) -> str | None:
        if pid in named:
            return named[pid]
        if "chrom" in command:
            if "--type=renderer" in command:
                return "browser_pages"
            return "browser_gpu" if "--type=gpu-process" in command else "browser_other"
        return "browser_driver" if "playwright" in command else None

    return group


def _drive_pages(
    browser, url: str, pages: int, seconds: int, fps: int | None, window: CpuWindow, beside
) -> tuple[list[dict], dict[str, float]]:
    """Open the pages, start each one's session, hold the keys, with `beside()` started in
    a thread just before they are first held and joined after; each page's user, session and the
    inputs it sent (counted by its worker), and the cores used while keys were held."""
    opened = []
    for i in range(pages):
        page = browser.new_page(viewport={"width": 960, "height": 640})
        page.goto(f"{url}?user=bench-ui-{i}" + ("" if fps is None else f"&fps={fps}"))
        page.wait_for_function("!document.getElementById('start').disabled", timeout=20000)
        page.click("#start")
        opened.append(page)
    for page in opened:
        page.wait_for_function("window.assistPage.states > 10", timeout=30000)
    # the bare client opens its session now (a new session's world stalls every session's
    # commands for a moment) and is sending, past its own warm-up, when the keys go down
    alongside = threading.Thread(target=beside, daemon=True)
    alongside.start()
    time.sleep(WARMUP_S)
    window.start()
    for step in range(int(seconds / HOLD_S)):
        key = KEYS[step % len(KEYS)]
        for page in opened:
            page.keyboard.down(key)
        time.sleep(HOLD_S)
        for page in opened:
            page.keyboard.up(key)
    cores = window.stop()
    alongside.join(60)
    time.sleep(0.3)
    out = []
    for i, page in enumerate(opened):
        figures = page.evaluate(
            "({session: window.assistPage.session, inputs: window.assistPage.inputs,"
            " presses: window.assistPage.presses})"
        )
        out.append({"user": f"bench-ui-{i}", **figures})
    return out, cores


def run(
    pages: int = 4,
    seconds: int = 16,
    verbose: bool = False,
    fps: int | None = None,
    beside: bool = False,
) -> dict:
    from playwright.sync_api import sync_playwright

    from ui.server import vendor_missing

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None or vendor_missing():
        raise SystemExit(
            "assist bench ui: needs chromium and the npm packages: bash scripts/setup.sh"
        )
    import zenoh

    with Supervisor.on_free_ports(SESSION_SERVICES, verbose=verbose) as services:
        services.wait_ready()
        config = zenoh_config(connect=services.client_endpoints())
        alone = measure_session(config, int(seconds * 100), "bench-ui-bare")
        alongside: dict = {}

        def bare_beside() -> None:
            if beside:
                alongside.update(measure_session(config, int(seconds * 100), "bench-ui-beside"))

        with zenoh.open(zenoh_config(connect=services.client_endpoints())) as zsession:
            server = _UiProcess(services.client_endpoints())
            try:
                with sync_playwright() as driver:
                    browser = driver.chromium.launch(
                        executable_path=chromium, args=["--no-sandbox"]
                    )
                    window = CpuWindow(_group(services, server))
                    try:
                        driven, cores = _drive_pages(
                            browser, server.url, pages, seconds, fps, window, bare_beside
                        )
                        stats = [robot_stats(zsession, d["user"], d["session"]) for d in driven]
                        with urllib.request.urlopen(server.url + "health", timeout=10) as reply:
                            hops = json.load(reply)["inputs"]
                    finally:
                        browser.close()
            finally:
                server.stop()
    if beside and not alongside:
        raise RuntimeError("the bare client beside the pages did not finish")
    out = {**figures(stats, driven, alone, fps), "hops": hops, "cpu_cores": cores}
    if beside:
        out["bare_beside"] = {k: alongside[k] for k in ("p50_ms", "p99_ms", "lost")}
    return out


def pressed(stats: list[dict], driven: list[dict]) -> list[float]:
    """The ms of the inputs a key's press or release made (stamped with the key event's
    time): the robot's record of each page's commands is in the order the page sent them."""
    out = []
    for robot, page in zip(stats, driven, strict=True):
        if robot["commands"] != page["inputs"]:
            continue  # some were lost: the indices no longer line up
        out += [robot["accepted_ms"][i] for i in page["presses"]]
    return out


def figures(stats: list[dict], driven: list[dict], bare: dict, fps: int | None) -> dict:
    """The issue's figures from the robot's records of the pages' sessions and the bare run."""
    accepted = [ms for s in stats for ms in s["accepted_ms"]]
    presses = pressed(stats, driven)
    sent = sum(d["inputs"] for d in driven)
    pages = len(driven)
    p50, p99 = percentiles(accepted, 50, 99)
    press_p50, press_p99 = percentiles(presses, 50, 99) if presses else (None, None)
    per_page = [percentiles(s["accepted_ms"], 99)[0] for s in stats]
    return {
        "ui": {
            "p50_ms": p50,
            "p99_ms": p99,
            "p99_ms_per_page": per_page,
            "press_p50_ms": press_p50,
            "press_p99_ms": press_p99,
            "presses": len(presses),
        },
        "bare": {"p50_ms": bare["p50_ms"], "p99_ms": bare["p99_ms"], "lost": bare["lost"]},
        "inputs": sent,
        "lost": sent - sum(s["commands"] for s in stats),
        "pages": pages,
        "fps": 30 if fps is None else fps,
        "ratio_p99": p99 / bare["p99_ms"],
    }


def report(figures: dict) -> list[str]:
    ui, bare = figures["ui"], figures["bare"]
    return [
        f"{figures['pages']} pages, {figures['inputs']} inputs, lost {figures['lost']}",
        f"key held -> accepted:  p50 {ui['p50_ms']:.2f} ms, p99 {ui['p99_ms']:.2f} ms",
        f"  the {ui['presses']} presses and releases: p50 {ui['press_p50_ms']:.2f} ms, "
        f"p99 {ui['press_p99_ms']:.2f} ms",
        f"bare client:           p50 {bare['p50_ms']:.2f} ms, p99 {bare['p99_ms']:.2f} ms",
        *(
            [
                f"bare client beside:    p50 {figures['bare_beside']['p50_ms']:.2f} ms, "
                f"p99 {figures['bare_beside']['p99_ms']:.2f} ms (while the pages drive)"
            ]
            if "bare_beside" in figures
            else []
        ),
        f"target p99 <= 2 x bare + 5 = {2 * bare['p99_ms'] + 5:.2f} ms",
        *_hop_lines(figures.get("hops")),
        *(
            ["cores used: " + ", ".join(f"{k} {v:.2f}" for k, v in figures["cpu_cores"].items())]
            if figures.get("cpu_cores")
            else []
        ),
    ]


def _hop_lines(hops: dict | None) -> list[str]:
    """The inputs' path split at the server, where it recorded any."""
    if not hops or not hops["inputs"]:
        return []
    to, at = hops["page_to_server"], hops["in_server"]
    return [
        f"  stamp -> server read: p50 {to['p50_ms']:.2f} ms, p99 {to['p99_ms']:.2f} ms; "
        f"server read -> put: p50 {at['p50_ms']:.2f} ms, p99 {at['p99_ms']:.2f} ms"
    ]
