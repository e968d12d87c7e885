"""assist bench ui: from a key press in the browser page to the command accepted in the robot.

Debian's headless Chromium (Playwright) opens `--pages` participant pages of `assist ui`,
each its own user and real-clock session on services of the bench's own, and holds keys on
all of them at once: w, a, s, d in turn, a second each, so every arm moves in small squares.
Each input leaves the page's worker stamped with the key event's time (the first of a
press) or its send time (the 100 Hz repeats while the key is held); the robot records, per
command, when it was accepted (docs/protocol.md, stats: `accepted_ms`). The baseline, in the
same run on the same services: the bare Python client of `assist bench latency` at 100 Hz.
`lost`: inputs the pages sent that the robot never got as commands.
"""

from __future__ import annotations

import argparse
import asyncio
import shutil
import threading
import time

from bench.common import percentiles, robot_stats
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


def main(options: argparse.Namespace) -> dict:
    return run(options.pages, options.seconds, options.verbose)


class _UiThread:
    """`assist ui` on port 0 in a thread of this process."""

    def __init__(self, zsession):
        from ui.server import serve

        self.loop = asyncio.new_event_loop()
        ready = threading.Event()
        self.url = ""

        def announce(url: str) -> None:
            self.url = url
            ready.set()

        self.task = self.loop.create_task(serve(zsession, "127.0.0.1", 0, announce))
        self.thread = threading.Thread(target=self.loop.run_until_complete, args=(self.task,))
        self.thread.start()
        if not ready.wait(20):
            raise RuntimeError("assist ui did not start")

    def stop(self) -> None:
        self.loop.call_soon_threadsafe(self.task.cancel)
        self.thread.join(10)


def _drive_pages(browser, url: str, pages: int, seconds: int) -> list[dict]:
    """Open the pages, start each one's session, hold the keys; each page's user, session
    and the inputs it sent (counted by its worker)."""
    opened = []
    for i in range(pages):
        page = browser.new_page(viewport={"width": 960, "height": 640})
        page.goto(f"{url}?user=bench-ui-{i}")
        page.wait_for_function("!document.getElementById('start').disabled", timeout=20000)
        page.click("#start")
        opened.append(page)
    for page in opened:
        page.wait_for_function("window.assistPage.states > 10", timeout=30000)
    time.sleep(WARMUP_S)
    for step in range(int(seconds / HOLD_S)):
        key = KEYS[step % len(KEYS)]
        for page in opened:
            page.keyboard.down(key)
        time.sleep(HOLD_S)
        for page in opened:
            page.keyboard.up(key)
    time.sleep(0.3)
    out = []
    for i, page in enumerate(opened):
        figures = page.evaluate(
            "({session: window.assistPage.session, inputs: window.assistPage.inputs})"
        )
        out.append({"user": f"bench-ui-{i}", **figures})
    return out


def run(pages: int = 4, seconds: int = 16, verbose: bool = False) -> dict:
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
        bare = measure_session(config, int(seconds * 100), "bench-ui-bare")
        with zenoh.open(zenoh_config(connect=services.client_endpoints())) as zsession:
            server = _UiThread(zsession)
            try:
                with sync_playwright() as driver:
                    browser = driver.chromium.launch(
                        executable_path=chromium, args=["--no-sandbox"]
                    )
                    try:
                        driven = _drive_pages(browser, server.url, pages, seconds)
                        stats = [robot_stats(zsession, d["user"], d["session"]) for d in driven]
                    finally:
                        browser.close()
            finally:
                server.stop()
    accepted = [ms for s in stats for ms in s["accepted_ms"]]
    sent = sum(d["inputs"] for d in driven)
    p50, p99 = percentiles(accepted, 50, 99)
    per_page = [percentiles(s["accepted_ms"], 99)[0] for s in stats]
    return {
        "ui": {"p50_ms": p50, "p99_ms": p99, "p99_ms_per_page": per_page},
        "bare": {"p50_ms": bare["p50_ms"], "p99_ms": bare["p99_ms"], "lost": bare["lost"]},
        "inputs": sent,
        "lost": sent - sum(s["commands"] for s in stats),
        "pages": pages,
        "ratio_p99": p99 / bare["p99_ms"],
    }


def report(figures: dict) -> list[str]:
    ui, bare = figures["ui"], figures["bare"]
    return [
        f"{figures['pages']} pages, {figures['inputs']} inputs, lost {figures['lost']}",
        f"key press -> accepted: p50 {ui['p50_ms']:.2f} ms, p99 {ui['p99_ms']:.2f} ms",
        f"bare client:           p50 {bare['p50_ms']:.2f} ms, p99 {bare['p99_ms']:.2f} ms",
        f"target p99 <= 2 x bare + 5 = {2 * bare['p99_ms'] + 5:.2f} ms",
    ]
