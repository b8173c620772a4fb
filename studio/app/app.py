"""The guidance studio: a Viser app to place fields, watch the guidance work, execute, export.

StudioApp composes the GUI's folders, each a panel owning its typed handles (policy_panel.py,
scene_panel.py, fields_panel.py, paths_panel.py, video_panel.py, guidance_panel.py,
watch_panel.py, lookahead_panel.py, views_panel.py, execute_panel.py, config_panel.py), over a
session store that knows nothing of viser (store.py).
The world, its cloud and the arm are the stage's (stage.py); drawing a preview is a pure function
of the preview and the view's options (drawing.py), which preview_drawer.py reads from the panels
and painter.py pushes to the scene; executing and rolling out are execution.py's; a click in the
scene is scene_clicks.py's. This file loads scenes, computes previews and gives the parts what
they need as small callables and protocols.

Threads: viser runs GUI callbacks on its own pool. They only edit the session (through the store,
under its lock) and submit work to one LatestWorker, which owns the PyBullet world and the policy:
sampling, execution and rollouts run there, the newest request replacing any still waiting. Scene
and GUI handles are server-wide, so every tab sees one state; the store rewrites the session file
(atomically) on each change and its listener here queues the preview that goes with it.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import viser
from viser.extras import ViserUrdf

from energies.config import ConfigError
from energies.field_cache import FieldCache
from studio.app.clouds import LoadedCloud, load_cloud_file
from studio.app.command import on_device
from studio.app.config_panel import ConfigPanel
from studio.app.execute_panel import ExecutePanel
from studio.app.execution import Executor
from studio.app.field_points import FieldPoints
from studio.app.fields_panel import FieldsPanel
from studio.app.guidance_panel import GuidancePanel
from studio.app.inputs import guarded
from studio.app.lookahead_panel import LookaheadPanel
from studio.app.painter import PreviewPainter
from studio.app.panda import arm_meshes
from studio.app.paths_panel import PathsPanel
from studio.app.policy_panel import PolicyPanel, checkpoint_label, checkpoint_of, session_key
from studio.app.preview import Preview, compute_preview
from studio.app.preview_drawer import PreviewDrawer
from studio.app.preview_mode import planned_mode
from studio.app.scene_clicks import scene_click
from studio.app.scene_panel import NONE, ScenePanel
from studio.app.shell import ShellMesh, field_shell
from studio.app.stage import Stage
from studio.app.state import Session, range_problems
from studio.app.store import SessionStore
from studio.app.tab_sync import TabSync
from studio.app.video_panel import VideoPanel
from studio.app.views import SphereView, arm_sphere_view
from studio.app.views_panel import ViewsPanel
from studio.app.watch_panel import WatchPanel
from studio.app.worker import LatestWorker
from studio.configs import default_config_name, placed_config, shipped_config
from studio.control.planner import table_top
from studio.control.rollout import EpisodeResult, robot_model
from studio.policies.checkpoint import load_policy
from studio.policies.observation import observe
from studio.sim.scene import load_named, shipped_scenes
from studio.sim.world import World


class StudioApp:
    def __init__(
        self,
        server: viser.ViserServer,
        policy: Any,
        scene: str | None = None,
        seed: int | None = None,
        cloud_path: str | None = None,
        session_path: str | Path | None = None,
        device: str = "cpu",
        policy_name: str | None = None,
        policy_file: str | Path | None = None,
        restore_policy: bool = False,
    ) -> None:
        """`policy_name`: what the page calls the policy (its checkpoint's file name; by default
        the policy's type); `policy_file`: the checkpoint it was loaded from (None: no file, a
        factory's). With `restore_policy` (no --policy given) the policy the session file names
        replaces it, on the worker, before the first preview."""
        # The studio's batches are small: one intra-op thread is faster than two for them
        # (`omniguide bench studio` measures a slider change to the update sent).
        torch.set_num_threads(1)
        self.server = server
        self.policy = policy  # already on `device` (studio.app.command.on_device)
        self.policy_name = policy_name or type(policy).__name__
        self._launched = (policy, Path(policy_file) if policy_file is not None else None)
        self.device = device  # where the preview and the rollout compute
        # an unreadable file is set aside and out-of-range values clamped: the studio always starts
        self.store = SessionStore.open(
            session_path, shipped_scenes(), scene, seed, fresh=self._fresh_session
        )
        self.store.subscribe(self._on_session_change)
        user_cloud: LoadedCloud | None = load_cloud_file(cloud_path) if cloud_path else None
        # after the checks above, so a refused start leaves no thread
        self.worker = LatestWorker(on_error=self._worker_failed)
        self.preview: Preview | None = None
        self.previews = 0  # previews drawn
        self.last_sent = 0.0  # perf_counter when the last preview finished sending
        self.report = ""
        self.notices: deque[tuple[str, str, bool]] = deque(maxlen=50)  # (title, body, error)
        self._failed = False  # the status line shows a worker error
        self._field_cache: tuple[Any, Any] | None = None  # (unused, the last preview's field)
        self._fields = FieldCache()
        self.arm_spheres: SphereView | None = None  # the arm's collision spheres as it stands
        robot, ghost = arm_meshes(server)
        # Lit for a browser without a GPU, which draws every frame on the CPU: no shadow maps
        # (each draws the meshes again; nothing but the arm would take a shadow), and a sky light
        # in place of the environment map, whose lookups were the costliest part of each pixel.
        server.scene.configure_default_lights(cast_shadow=False)
        server.scene.configure_environment_map(None)
        server.scene.add_light_hemisphere(  # three.js lights it from its position: from above
            "/sky",
            sky_color=(255, 255, 255),
            ground_color=(120, 110, 100),
            intensity=1.5,
            position=(0.0, 0.0, 1.0),
        )
        server.initial_camera.position = (1.45, -1.05, 0.95)
        server.initial_camera.look_at = (0.45, 0.0, 0.15)
        self._build_gui(robot, ghost, user_cloud)
        self.policy_name = self.policy_panel.launched
        self.policy_panel.show(self.policy_name)
        self.fields.sync()
        saved = self.session.policy
        launched = session_key(self._launched[1])
        if restore_policy and saved is not None and saved != launched:
            self.worker.submit(lambda: self._restore_policy_job(saved))
        elif saved != launched:
            self.store.update(policy=launched)  # the session names the policy that runs
        self._run(self._load_scene_job)

    def _fresh_session(self, session: Session) -> Session:
        """A fresh session runs what eval runs on its scene with the launched policy: the config
        made for them (studio.configs.default_config_name), placed on its scene
        (studio.configs.placed_config), not the sliders' own defaults."""
        conditioned = bool(getattr(self.policy, "conditioned", 0))
        name = default_config_name(session.scene, conditioned=conditioned)
        scene = load_named(session.scene, session.scene_seed)
        return session.with_config(placed_config(shipped_config(name), scene), name)

    def _on_session_change(self, before: Session, after: Session) -> None:
        """Every change of the session re-samples, but the rollout's length, which no preview
        reads; a new scene's load job samples it itself."""
        if replace(before, rollout_chunks=after.rollout_chunks) == after:
            return
        if (before.scene, before.scene_seed) == (after.scene, after.scene_seed):
            self.request_preview()

    @property
    def session(self) -> Session:
        return self.store.session

    @property
    def session_path(self) -> Path | None:
        return self.store.path

    def set_knob(self, name: str, value: Any) -> None:
        self.store.set_knob(name, value)

    def _run(self, job: Any) -> None:
        self.worker.submit(job)

    def request_preview(self) -> None:
        self.worker.submit(self.compute_and_draw, key="preview")

    def notify(self, title: str, body: str, error: bool = False) -> None:
        """A notification in every open tab; errors also become the report."""
        self.notices.append((title, body, error))
        for client in self.server.get_clients().values():
            client.add_notification(
                title, body, color="red" if error else None, auto_close_seconds=8.0
            )
        if error:
            self.report = f"{title}: {body}"

    # ------------------------------------------------------------------------------ GUI
    def _build_gui(
        self, robot: ViserUrdf, ghost: ViserUrdf, user_cloud: LoadedCloud | None
    ) -> None:
        """The folders, top to bottom, each a panel owning its handles; the stage, the drawer
        and the executor over them."""
        gui, scene, store = self.server.gui, self.server.scene, self.store
        session = store.session
        self.policy_panel = PolicyPanel(
            gui, (self.policy_name, self._launched[1]), self.notify, self.choose_policy
        )
        self.scene_panel = ScenePanel(gui, shipped_scenes(), session, self, self.notify)
        self.stage = Stage(scene, robot, self.scene_panel, store, user_cloud)
        self.fields = FieldsPanel(gui, scene, store, self._refresh_gui, self.notify)
        self.paths = PathsPanel(
            gui, scene, store, self.notify, self._run, lambda: self.world, self._refresh_gui
        )
        self.video = VideoPanel(gui, self.paths, self.notify)
        self.guidance = GuidancePanel(gui, store, self.notify)
        self.watch = WatchPanel(
            gui,
            ghost,
            session.knobs.steps,
            lambda: self.preview,
            lambda: self.drawer.step(),
            lambda: self.drawer.ghost(),
            self.notify,
        )
        self.lookahead = LookaheadPanel(gui, scene, self.notify)
        self.views = ViewsPanel(gui, session.field.lower, session.field.upper)
        self.painter = PreviewPainter(scene, self.watch, self.views)
        self.execution = ExecutePanel(gui, session.rollout_chunks, self, self.notify)
        self.drawer = PreviewDrawer(
            self.server,
            self.painter,
            (self.watch, self.views, self.execution),
            lambda: self.preview,
            lambda: self.arm_spheres,
            self._cached_field,
            lambda: self.session,
        )
        self.executor = Executor(self, self.stage, (self.execution, self.scene_panel), self._run)
        self.config = ConfigPanel(gui, store, self.notify, self._show_import)
        self.drawer.wire(self.request_slice, self.notify)
        scene.on_click()(
            guarded(
                self.notify,
                "Click in the scene",
                lambda event: scene_click(
                    event, self.paths, self.fields, self.stage, self.mark_relevant
                ),
            )
        )
        self.tab_sync = TabSync()  # several tabs editing one slider end on the server's value
        self.tab_sync.watch(
            *self.guidance.inputs(), self.watch.step_slider, self.watch.ghost_slider
        )

    def _refresh_gui(self) -> None:
        """Puts the session's values into the widgets (after an import or a restart)."""
        s = self.session
        self.guidance.refresh(s)
        self.fields.refresh(s)
        self.paths.refresh(s)
        self.execution.refresh(s.rollout_chunks)

    # ------------------------------------------------------------------------------ policy
    def choose_policy(self, label: str) -> None:
        """The policy of the dropdown's `label` and the guidance config made for it on this scene
        (studio.configs.default_config_name), loaded on the worker; the newest choice
        wins over one still waiting."""
        self.worker.submit(lambda: self._policy_job(label), key="policy")

    def _policy_job(self, label: str) -> None:
        if label == self.policy_name:
            return  # (the dropdown set back to the policy that runs)
        if label not in self.policy_panel.choices:
            raise ValueError(f"no policy {label!r}; choices are {list(self.policy_panel.choices)}")
        file = self.policy_panel.choices[label]
        try:
            policy = self._load_policy(file)
            scene = self.session.scene
            name = default_config_name(scene, conditioned=bool(getattr(policy, "conditioned", 0)))
            config = placed_config(shipped_config(name), load_named(scene, self.session.scene_seed))
            with self.store.lock:
                session = self.session.with_config(config, name)
                problems = range_problems(session)
                if problems:
                    raise ConfigError(f"{name}: " + "; ".join(problems))
                self._use_policy(policy, label)
                self.store.put(replace(session, policy=session_key(file)))
        except Exception:
            self.policy_panel.show(self.policy_name)  # the dropdown back on what runs
            raise
        self._refresh_gui()
        self._show_import()
        self.notify("Policy", f"{label}, with {name} for {scene}")

    def _restore_policy_job(self, key: str) -> None:
        """The session's policy at a restart (its config is the session's own)."""
        file = checkpoint_of(key)
        label = self.policy_panel.label_of(file)
        if label is None:  # another file than the shipped ones and the one started with
            label = checkpoint_label(file)
            self.policy_panel.choices[label] = file
            self.policy_panel.dropdown.options = tuple(self.policy_panel.choices)
        try:
            self._use_policy(self._load_policy(file), label)
        except Exception as error:
            self.store.update(policy=session_key(self._launched[1]))
            raise ValueError(
                f"{self.session_path}: policy: {error}; running {self.policy_name}"
            ) from error

    def _load_policy(self, file: Path | None) -> Any:
        if file is None:  # the policy the studio was started with, not from a file
            return self._launched[0]
        return on_device(load_policy(file), str(file), self.device)

    def _use_policy(self, policy: Any, label: str) -> None:
        self.policy, self.policy_name = policy, label
        self.preview = None  # the old policy's
        self.policy_panel.show(label)

    # ------------------------------------------------------------------------------ scene
    def switch_scene(self, name: str, seed: int) -> None:
        if name not in shipped_scenes():
            self.notify("Scene", f"no scene {name!r}", error=True)
            return
        self.store.update(scene=name, scene_seed=seed, task_relevant=())
        self.clear_report()  # the report was the old scene's
        self.stage.user_cloud = None
        self.scene_panel.relevant_dropdown.value = NONE  # the marks are the old scene's
        self._run(self._load_scene_job)

    def reset(self) -> None:
        """The scene's start state again (the Reset button); the last report is gone with it."""
        self.clear_report()
        self._run(self._load_scene_job)

    def clear_report(self) -> None:
        self.report = ""
        self._failed = False
        self.execution.status.content = "Ready."

    def redraw_preview(self) -> None:
        """The latest preview drawn again (another sample picked), on the worker."""
        self._run(self._draw_preview)

    def redraw_shell(self) -> None:
        self._run(self._draw_shell)

    def redraw_field_points(self) -> None:
        self.stage.draw_field_points()

    def _load_scene_job(self) -> None:
        self.reset_world()
        self.compute_and_draw()

    def reset_world(self) -> None:
        """The session's scene in its start state, captured and shown (Reset, a rollout)."""
        self.painter.remove_arrows()  # the old scene's; the preview redraws
        self.stage.load()
        self._field_cache = None
        self.stage.show()

    def set_cloud(self, loaded: LoadedCloud) -> None:
        self.stage.user_cloud = loaded
        self._run(self._load_scene_job)

    def _reload_cloud_job(self) -> None:
        self._field_cache = None
        self.stage.capture()
        self.compute_and_draw()

    def choose_relevant(self, name: str) -> None:
        """The task-relevant object is `name`, or none ("(none)"): its points leave the field."""
        relevant = () if name == NONE else (name,)
        with self.store.lock:
            if relevant == self.session.task_relevant or name in self.session.task_relevant:
                return  # (several marks from an older session stay until another is chosen)
            self.store.update(task_relevant=relevant)
            self._run(self._reload_cloud_job)

    def mark_relevant(self, name: str) -> None:
        """A click on an object's points marks it; the dropdown shows it ("(none)" unmarks)."""
        if not self.scene_panel.mark(name):  # its on_update calls choose_relevant
            self.choose_relevant(name)

    def _cached_field(self) -> Any:
        """The last preview's field as the views query it: CPU points in, CPU distances out,
        wherever (--device) the field lives; None before the first field."""
        if self._field_cache is None:
            return None
        field, device = self._field_cache[1], self.device
        if device == "cpu":
            return field
        return lambda points: field(points.to(device)).cpu()

    def shell_mesh(self, spacing: float = 0.02) -> ShellMesh | None:
        """The barrier shell: the faces between grid samples nearer to the field's obstacles than
        the barrier d and those farther (studio.app.shell); None before the first field."""
        field = self._cached_field()
        if field is None:
            return None
        box = self.session.field
        return field_shell(field, box.lower, box.upper, spacing, self.session.knobs.barrier)

    def _draw_shell(self) -> None:
        self.drawer.shell(self.shell_mesh() if self.scene_panel.show_shell.value else None)

    # ------------------------------------------------------------------------------ preview
    def compute_and_draw(self) -> None:
        """A preview of the session in the world as it stands, drawn (on the worker)."""
        world = self.world
        if world is None:
            return
        with self.store.lock:
            session = self.session
        config = session.guidance_config()
        robot = robot_model(world.scene)
        self.arm_spheres = arm_sphere_view(robot, *world.joint_state())
        if self.device != "cpu":
            robot = robot_model(world.scene, self.device)
        context = self.policy.prepare(observe(world))
        planned = planned_mode(self.policy, world, config, robot, context, session.scene_seed)
        mode = planned.mode
        if mode is not None:
            context = self.policy.with_mode(context, mode)
        conditioned = bool(getattr(self.policy, "conditioned", False))
        self.policy_panel.show_mode(mode, conditioned)
        field_cloud = self.stage.field_points(session)
        # Rebuilt only when the field's cloud (its occupancy) or box changed: a slider, a weight or
        # a repeller leaves the distance transform as it was.
        cloud = field_cloud if len(field_cloud) else None
        field = self._fields.build(config, cloud, device=self.device)
        self._field_cache = (None, field)
        preview = compute_preview(
            self.policy,
            robot,
            context,
            config,
            field_cloud,
            session.samples,
            field,
            support_height=table_top(world),
        )
        preview.mode, preview.mode_scores = mode, planned.scores
        self.preview = preview
        # the mode look-ahead's, else (an unconditioned policy) the noise look-ahead's, if it ran
        self.lookahead.set(planned.view or preview.lookahead)
        self._draw_preview()
        if self._failed:  # working again: the error's status line has served
            self._failed = False
            self.execution.status.content = "Ready."

    def picked(self, preview: Preview) -> int:
        """The sample to show and execute: the one chosen in the GUI, else the lowest energy."""
        return self.drawer.picked(preview)

    def _draw_preview(self) -> None:
        preview = self.preview
        if preview is None:
            return
        self.drawer.draw(preview)
        self.previews += 1
        self.last_sent = time.perf_counter()
        self._draw_shell()
        if self.views.show_slice.value:  # the field may have changed with the preview
            self.drawer.slice()

    def request_slice(self) -> None:
        """The slice queries the field (torch): on the worker, the newest request winning."""
        self.worker.submit(self.drawer.slice, key="slice")

    def _worker_failed(self, error: Exception) -> None:
        """Every failed worker request: a notification in each tab and the status line."""
        message = f"{type(error).__name__}: {error}"
        self._failed = True
        self.execution.status.content = f"**Failed**: {message}"
        self.notify("Studio error", message, error=True)

    # ------------------------------------------------------------------------------ execution
    def execute(self, count: int) -> None:
        self.executor.execute(count)

    def rollout(self, chunks: int) -> None:
        """Eval's closed-loop episode in the studio's world, reset to the scene's start first."""
        self.executor.rollout(chunks)

    def set_rollout_chunks(self, chunks: int) -> None:
        """The rollout's re-plans (the Execute folder's slider), kept in the session."""
        self.store.update(rollout_chunks=chunks)

    def show_report(self, report: str) -> None:
        """An execution's report line, in the status line (it replaces an earlier error's)."""
        self.report = report
        self._failed = False
        self.execution.status.content = report

    def _show_import(self) -> None:
        """An imported session: its fields' gizmos, the widgets, its paths."""
        self.fields.sync()
        self.paths.draw()

    # ------------------------------------------------------------------------------ aliases
    # Names that callers outside the app's own tests use (the studio bench, the browser test),
    # and the tests' names for what the stage and the executor hold.
    @property
    def policy_text(self) -> viser.GuiMarkdownHandle:
        return self.policy_panel.text

    @property
    def world(self) -> World | None:
        return self.stage.world

    @property
    def cloud(self) -> np.ndarray:
        return self.stage.cloud

    @property
    def cloud_ids(self) -> np.ndarray | None:
        return self.stage.cloud_ids

    @property
    def field_cloud(self) -> np.ndarray:
        return self.stage.field_cloud

    @property
    def field_view(self) -> FieldPoints | None:
        return self.stage.field_view

    @property
    def last_rollout(self) -> tuple[EpisodeResult, np.ndarray] | None:
        return self.executor.last_rollout

    @property
    def animation_delay(self) -> float:
        return self.executor.animation_delay

    @animation_delay.setter
    def animation_delay(self, seconds: float) -> None:
        self.executor.animation_delay = seconds

    @property
    def click_mode(self) -> viser.GuiDropdownHandle:
        return self.fields.click_mode

    @property
    def ghost(self) -> ViserUrdf:
        return self.watch.ghost

    @property
    def ghost_toggle(self) -> viser.GuiCheckboxHandle:
        return self.watch.ghost_toggle

    def add_attractor(self, position: tuple[float, float, float], sigma: float = 0.2) -> str:
        return self.fields.add_attractor(position, sigma)

    def close(self) -> None:
        self.tab_sync.close()
        self.worker.stop()
        self.stage.close()
