"""Executing in the studio's world: h actions of the picked sample, or eval's closed-loop rollout,
animated on the arm, with the contacts marked and a report line in the Execute folder.

Both run as jobs on the worker (which owns the world); while the arm moves, the Execute and Scene
folders disable what would disturb it. What an execution asks of the studio (the latest preview,
a re-plan, a reset world) is the small Studio protocol.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from studio.app.episodes import CLEARANCE_RANGE, episode_report, robot_clearance
from studio.app.execute_panel import ExecutePanel
from studio.app.preview import Preview
from studio.app.scene_panel import ScenePanel
from studio.app.stage import Stage
from studio.app.store import SessionStore
from studio.control.planner import GuidedPlanner
from studio.control.rollout import EpisodeResult, run_episode
from studio.sim.world import StepReport


class Studio(Protocol):
    @property
    def store(self) -> SessionStore: ...
    @property
    def policy(self) -> Any: ...
    @property
    def device(self) -> str: ...
    @property
    def preview(self) -> Preview | None: ...
    def picked(self, preview: Preview) -> int: ...
    def reset_world(self) -> None: ...
    def compute_and_draw(self) -> None: ...
    def show_report(self, report: str) -> None: ...


class Executor:
    def __init__(
        self,
        studio: Studio,
        stage: Stage,
        panels: tuple[ExecutePanel, ScenePanel],
        run: Callable[[Callable[[], None]], None],
    ) -> None:
        """`run`: submits a job to the worker."""
        self.studio, self.stage, self.run = studio, stage, run
        self.panel, self.scene_panel = panels
        self.animation_delay = 0.02  # seconds between executed actions as the arm animates
        # the last rollout's episode and its executed (q, finger) per step, (T, 8)
        self.last_rollout: tuple[EpisodeResult, np.ndarray] | None = None

    def set_busy(self, busy: bool) -> None:
        self.panel.set_busy(busy)
        self.scene_panel.set_busy(busy)

    def execute(self, count: int) -> None:
        self.set_busy(True)
        self.panel.status.content = f"Executing {count} actions…"
        self.run(lambda: self._execute_job(count, chunks=1))

    def rollout(self, chunks: int) -> None:
        """Eval's closed-loop episode in the studio's world, reset to the scene's start first."""
        self.set_busy(True)
        self.panel.status.content = (
            f"Rollout of up to {chunks} chunks: the world is reset to the scene's start…"
        )
        self.run(lambda: self._rollout_job(chunks))

    def _rollout_job(self, chunks: int) -> None:
        """studio.control.rollout.run_episode with studio.control.planner.GuidedPlanner, as eval
        runs it: each re-plan perceives the world again (moved objects, the dynamic obstacle, demo
        progress)."""
        try:
            studio = self.studio
            with studio.store.lock:
                session = studio.store.session
            studio.reset_world()  # the scene's start state: the same episode as eval's
            world = self.stage.world
            assert world is not None
            planner = GuidedPlanner(studio.policy, session.guidance_config())
            contacts: list[Any] = []
            executed: list[np.ndarray] = []
            clearance = [CLEARANCE_RANGE]

            def on_action(report: StepReport) -> None:
                executed.append(np.concatenate([report.q, [report.finger]]))
                self.stage.show_arm(executed[-1])
                contacts.extend(report.contacts)
                self.stage.show_contacts(contacts)
                clearance[0] = min(clearance[0], robot_clearance(world))
                time.sleep(self.animation_delay)

            result = run_episode(  # eval's episode `--seed S`: scene seed S samples with S
                world.scene,
                session.scene_seed,
                studio.policy,
                planner,
                world=world,
                on_action=on_action,
                max_replans=chunks,
                device=studio.device,
            )
            self.last_rollout = (result, np.array(executed).reshape(-1, 8))
            studio.show_report(episode_report(result, clearance[0]))
            self.stage.capture()  # objects moved: the next preview sees where they are now
            studio.compute_and_draw()
        finally:
            self.set_busy(False)

    def _execute_job(self, count: int, chunks: int) -> None:
        try:
            studio, world = self.studio, self.stage.world
            assert world is not None
            contacts = []
            for c in range(chunks):
                if c > 0 or studio.preview is None:
                    studio.compute_and_draw()
                preview = studio.preview
                assert preview is not None
                chunk = preview.chunks[studio.picked(preview) if c == 0 else preview.chosen]
                for action in chunk[:count]:
                    report = world.apply(action)
                    self.stage.show_arm(np.concatenate([report.q, [report.finger]]))
                    contacts.extend(report.contacts)
                    self.stage.show_contacts(contacts)
                    time.sleep(self.animation_delay)
                if world.success():
                    break
            safe = not contacts
            success = world.success()
            bodies = sorted({ct.body for ct in contacts})
            safety = "safe" if safe else "contact with " + ", ".join(bodies)
            studio.show_report(f"success: {'yes' if success else 'no'}; safety: {safety}")
            studio.compute_and_draw()
        finally:
            self.set_busy(False)
