"""The assist service's planner process: where real-clock sessions' optimised P is planned,
so that a cold plan (~120 ms) never holds up the 100 Hz inputs. (Planning on a thread of the
service held the input thread's GIL: input latency p99 8.4 ms against 2.1 ms.)

`PlannerProcess` is the one process (started with the first such session; it runs niced
and dies with the service). `BackgroundPlans` is a session's plan source
(learners/assist/optimised.py PlanSource) over it: a thread hands the newest request to the
process, and P follows the newest plan there is meanwhile.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Any

import numpy as np

from learners.assist.optimised import Solver
from learners.base.scene import Scene

log = logging.getLogger("assist.planner")
PLANNER_NICE = 10  # the planner process yields the CPU to the services' own work


def _planner_init() -> None:
    """In the planner process: die with the service, and be nice to it."""
    from services.supervisor import die_with_parent

    die_with_parent()
    os.nice(PLANNER_NICE)


class PlannerProcess:
    """A process for plans, started on first use. Start it from a thread that lives as long
    as the service: the process dies with the thread that started it (PR_SET_PDEATHSIG is
    per thread)."""

    def __init__(self):
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()

    def executor(self) -> Executor:
        with self._lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    1, mp_context=multiprocessing.get_context("spawn"), initializer=_planner_init
                )
                self._pool.submit(int).result()  # start its process now, from this thread
            return self._pool

    def shutdown(self) -> None:
        with self._lock:
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)


class BackgroundPlans:
    """One session's plans, made by an executor running `solver` (a picklable
    learners/assist/optimised.py Solver): the newest request wins; a plan made for an episode that
    has since been reset is dropped."""

    def __init__(self, scene: Scene, executor: Executor, solver: Solver):
        self.scene, self.executor, self.solver = scene, executor, solver
        self.plans: dict[int, Any] = {}
        self.made = self.failures = 0
        self._lock = threading.Condition()
        self._generation = 0
        self._wanted: tuple[int, int, np.ndarray] | None = None  # generation, goal, start
        self._thread: threading.Thread | None = None
        self._closed = False

    def request(self, goal: int, start: np.ndarray) -> None:
        with self._lock:
            self._wanted = (self._generation, goal, start.copy())
            if self._thread is None:
                self._thread = threading.Thread(target=self._serve, name="planner", daemon=True)
                self._thread.start()
            self._lock.notify_all()

    def latest(self, goal: int) -> Any:
        with self._lock:
            return self.plans.get(goal)

    def reset(self) -> None:
        with self._lock:
            self._generation += 1
            self.plans.clear()
            self._wanted = None

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._lock.notify_all()
        if self._thread is not None:
            self._thread.join()

    def _serve(self) -> None:
        while True:
            with self._lock:
                self._lock.wait_for(lambda: self._closed or self._wanted is not None)
                if self._closed:
                    return
                generation, goal, start = self._wanted
                self._wanted = None
                previous = self.plans.get(goal)
            try:
                plan = self.executor.submit(self.solver, self.scene, goal, start, previous)
                plan = plan.result()
            except Exception:  # the planner's process died: P stays the straight line
                log.exception("the planner failed")
                plan = None
            with self._lock:
                if plan is None:
                    self.failures += 1
                else:
                    self.made += 1
                if generation == self._generation:
                    self.plans[goal] = plan
