"""The guidance studio: a Viser app to place fields, watch the guidance work, execute, export.

StudioApp composes the GUI's folders, each a panel owning its typed handles (scene_panel.py,
fields_panel.py, paths_panel.py, guidance_panel.py, watch_panel.py, views_panel.py,
execute_panel.py, config_panel.py), over a session store that knows nothing of viser (store.py).
Drawing a preview is a pure function of the preview and the view's options (drawing.py), pushed
to the scene by painter.py. This file loads scenes and clouds, computes previews, executes and
rolls out, and gives the panels what they need as small callables and protocols.

Threads: viser runs GUI callbacks on its own pool. They only edit the session (through the store,
under its lock) and submit work to one LatestWorker, which owns the PyBullet world and the policy:
sampling, execution and rollouts run there, the newest request replacing any still waiting. Scene
and GUI handles are server-wide, so every tab sees one state; the store rewrites the session file
(atomically) on each change and its listener here queues the preview that goes with it.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import viser
import yourdfpy
from viser.extras import ViserUrdf

from energies.field_cache import FieldCache
from studio.app.cloud_world import cloud_obstacles, voxel_mesh
from studio.app.clouds import LoadedCloud, load_cloud_file
from studio.app.config_panel import ConfigPanel
from studio.app.drawing import (
    SPHERES_AT,
    ViewOptions,
    picked_sample,
    preview_drawing,
    sample_drawing,
    step_drawing,
)
from studio.app.episodes import CLEARANCE_RANGE, ROLLOUT_CHUNKS, episode_report, robot_clearance
from studio.app.execute_panel import ExecutePanel
from studio.app.field_points import FieldPoints, draw_field_points, split_cloud
from studio.app.fields_panel import FieldsPanel, ray_hit
from studio.app.guidance_panel import GuidancePanel
from studio.app.painter import PreviewPainter
from studio.app.paths_panel import PathsPanel
from studio.app.preview import Preview, compute_preview
from studio.app.scene_panel import NONE, ScenePanel
from studio.app.shell import ShellMesh, barrier_shell
from studio.app.state import Session
from studio.app.store import SessionStore
from studio.app.tab_sync import TabSync
from studio.app.views import SphereView, arm_sphere_view, energy_plot, field_slice
from studio.app.views_panel import ViewsPanel
from studio.app.watch_panel import WatchPanel
from studio.app.worker import LatestWorker
from studio.eval.perceive import field_floor
from studio.perception.cloud import scene_cloud
from studio.planner import HOLD_OPENING, GuidedPlanner, table_top
from studio.policies.observation import observe
from studio.rollout import EpisodeResult, robot_model, run_episode
from studio.scene import Scene, load_named, shipped_scenes
from studio.world import StepReport, World

log = logging.getLogger(__name__)


def _panda_urdf(collision: bool = False) -> yourdfpy.URDF:
    """pybullet_data's Panda with its visual meshes, or only its (coarse) collision meshes."""
    import pybullet_data

    root = Path(pybullet_data.getDataPath()) / "franka_panda"

    def handler(fname: str) -> str:
        return str(root / fname.removeprefix("package://"))

    return yourdfpy.URDF.load(
        str(root / "panda.urdf"),
        filename_handler=handler,
        load_meshes=not collision,
        build_scene_graph=True,
        load_collision_meshes=collision,
        build_collision_scene_graph=collision,
    )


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
    ) -> None:
        # The studio's batches are small: one intra-op thread beats two here (bench studio:
        # 63 ms vs 105 ms from a slider change to the update sent, on this 2-core machine).
        torch.set_num_threads(1)
        self.server = server
        self.policy = policy  # already on `device` (studio.app.command.on_device)
        self.device = device  # where the preview and the rollout compute
        # an unreadable file is set aside and out-of-range values clamped: the studio always starts
        self.store = SessionStore.open(session_path, shipped_scenes(), scene, seed)
        self.store.subscribe(self._on_session_change)
        self.user_cloud: LoadedCloud | None = load_cloud_file(cloud_path) if cloud_path else None
        # after the checks above, so a refused start leaves no thread
        self.worker = LatestWorker(on_error=self._worker_failed)
        self.world: World | None = None  # owned by the worker thread
        self.cloud = np.zeros((0, 3), np.float32)
        self.field_cloud = self.cloud  # the cloud above the table top, what the field is built from
        self.field_view: FieldPoints | None = None  # its repulsive / neutral / attractive split
        self.cloud_ids: np.ndarray | None = None
        self.preview: Preview | None = None
        self.previews = 0  # previews drawn
        self.last_sent = 0.0  # perf_counter when the last preview finished sending
        self.report = ""
        self.animation_delay = 0.02  # seconds between executed actions as the arm animates
        # the last rollout's episode and its executed (q, finger) per step, (T, 8)
        self.last_rollout: tuple[EpisodeResult, np.ndarray] | None = None
        self.notices: deque[tuple[str, str, bool]] = deque(maxlen=50)  # (title, body, error)
        self._failed = False  # the status line shows a worker error
        self._field_cache: tuple[Any, Any] | None = None  # (unused, the last preview's field)
        self._fields = FieldCache()
        self.arm_spheres: SphereView | None = None  # the arm's collision spheres as it stands
        self.urdf = ViserUrdf(server, _panda_urdf(), root_node_name="/robot")
        # The ghost is drawn with the URDF's collision meshes: with two visual Panda meshes a
        # software-WebGL browser drew 0.85 frames a second (27 with one), with these 15.
        ghost = ViserUrdf(
            server,
            _panda_urdf(collision=True),
            root_node_name="/ghost",
            collision_mesh_color_override=(0.6, 0.7, 1.0, 0.35),
            load_meshes=False,
            load_collision_meshes=True,
        )
        server.initial_camera.position = (1.45, -1.05, 0.95)
        server.initial_camera.look_at = (0.45, 0.0, 0.15)
        self._build_gui(ghost)
        self.fields.sync()
        self._run(self._load_scene_job)

    def _on_session_change(self, before: Session, after: Session) -> None:
        """Every change of the session re-samples; a new scene's load job samples it itself."""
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
        self.worker.submit(self._compute_and_draw, key="preview")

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
    def _build_gui(self, ghost: ViserUrdf) -> None:
        """The folders, top to bottom, each a panel owning its handles."""
        gui, scene, store = self.server.gui, self.server.scene, self.store
        session = store.session
        self.scene_panel = ScenePanel(gui, shipped_scenes(), session, self, self.notify)
        self.fields = FieldsPanel(gui, scene, store, self._refresh_gui)
        self.paths = PathsPanel(
            gui, scene, store, self.notify, self._run, lambda: self.world, self._refresh_gui
        )
        self.guidance = GuidancePanel(gui, store)
        self.watch = WatchPanel(
            gui, ghost, session.knobs.steps, lambda: self.preview, self._draw_step, self._draw_ghost
        )
        self.views = ViewsPanel(gui, session.field.lower, session.field.upper)
        self.painter = PreviewPainter(scene, self.watch, self.views)
        self.execution = ExecutePanel(gui, ROLLOUT_CHUNKS, self)
        self.config = ConfigPanel(gui, store, self.notify, self._show_import)
        self._wire_views()
        scene.on_click()(self._on_click)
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

    # ------------------------------------------------------------------------------ scene
    def switch_scene(self, name: str, seed: int) -> None:
        if name not in shipped_scenes():
            self.notify("Scene", f"no scene {name!r}", error=True)
            return
        self.store.update(scene=name, scene_seed=seed, task_relevant=())
        self.user_cloud = None
        self.scene_panel.relevant_dropdown.value = NONE  # the marks are the old scene's
        self._run(self._load_scene_job)

    def reset(self) -> None:
        """The scene's start state again (the Reset button)."""
        self._run(self._load_scene_job)

    def redraw_preview(self) -> None:
        """The latest preview drawn again (another sample picked), on the worker."""
        self._run(self._draw_preview)

    def redraw_shell(self) -> None:
        self._run(self._draw_shell)

    def redraw_field_points(self) -> None:
        self._draw_field_points()

    def _load_scene_job(self) -> None:
        self._reset_world()
        self._compute_and_draw()

    def _reset_world(self) -> None:
        """The session's scene in its start state, captured and shown (Reset, a rollout)."""
        s = self.session
        if self.world is not None:
            self.world.close()
        self.world = None  # a failed load leaves no closed world behind
        self.painter.remove_arrows()  # the old scene's; the preview redraws
        self.world = self._make_world(load_named(s.scene, s.scene_seed))
        self._field_cache = None
        self._capture()
        self._show_robot()
        objects = tuple(o.name for o in self.world.scene.objects)
        self.scene_panel.list_objects(objects, s.task_relevant)
        self.server.scene.add_point_cloud(
            "/contacts", np.zeros((0, 3)), (255, 0, 0), point_size=0.02
        )

    def _make_world(self, scene: Scene) -> World:
        """The scene's world; with an uploaded cloud, its table and robot only, and the cloud
        rebuilt as voxel boxes so that contacts with what the cloud shows are still detected."""
        if self.user_cloud is None:
            return World(scene)
        bare = replace(
            scene, objects=(), placements=(), target_from=(), drawer_from=(), dynamic=None
        )
        world = World(bare)
        top = scene.table_centre[2] + scene.table_size[2] / 2.0
        solid = cloud_obstacles(self.user_cloud.points, top)
        if len(solid):
            world.add_static_mesh("cloud", *voxel_mesh(solid))
        return world

    def _capture(self) -> None:
        assert self.world is not None
        if self.user_cloud is not None:
            loaded = self.user_cloud
            self.cloud, self.cloud_ids = loaded.points, None
            shown, colours, count = (
                loaded.display_points,
                loaded.display_colours,
                loaded.original_count,
            )
        else:
            removed = [n for n in self.session.task_relevant if n in self.world.bodies]
            captured = scene_cloud(self.world, 0.01, remove=removed)
            self.cloud, self.cloud_ids = captured.points, captured.body_ids
            shown, colours, count = captured.points, captured.colours, len(captured)
        self.server.scene.add_point_cloud("/cloud", shown, colours, point_size=0.006)
        self.scene_panel.show_cloud(count, len(shown), len(self.cloud))

    def _show_robot(self) -> None:
        assert self.world is not None
        q, finger = self.world.joint_state()
        self.urdf.update_cfg(np.concatenate([q, [finger]]))

    def set_cloud(self, loaded: LoadedCloud) -> None:
        self.user_cloud = loaded
        self._run(self._load_scene_job)

    def _reload_cloud_job(self) -> None:
        self._field_cache = None
        self._capture()
        self._compute_and_draw()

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

    def _on_click(self, event: Any) -> None:
        """A click in the scene: a point of the path being drawn, else what the Fields folder's
        click mode says, on the cloud point under the cursor."""
        if self.paths.drawing is not None:  # a drawn point lies at the height slider's z
            self.paths.draw_point(event.ray_origin, event.ray_direction)
            return
        mode = self.fields.click_mode.value
        if mode == "does nothing":
            return
        index = ray_hit(self.cloud, event.ray_origin, event.ray_direction)
        if index is None:
            return
        hit = self.cloud[index].astype(np.float64)
        if mode == "drops attractor":
            self.fields.add_attractor(tuple(hit))
        elif mode == "drops repeller":
            self.fields.add_repeller(tuple(hit), 0.05)
        elif mode == "marks relevant" and self.cloud_ids is not None and self.world is not None:
            body = int(self.cloud_ids[index])
            names = [n for n, b in self.world.bodies.items() if b == body]
            if names:
                self.mark_relevant(names[0])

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
        lo, hi = np.array(self.session.field.lower), np.array(self.session.field.upper)
        axes = [np.arange(lo[i], hi[i], spacing) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).astype(np.float32)
        with torch.no_grad():
            distance = field(torch.from_numpy(grid.reshape(-1, 3))).numpy()
        return barrier_shell(
            distance.reshape(grid.shape[:3]), lo, spacing, self.session.knobs.barrier
        )

    def _draw_shell(self) -> None:
        shell = self.shell_mesh() if self.scene_panel.show_shell.value else None
        if shell is None or len(shell.faces) == 0:
            self.server.scene.remove_by_name("/shell")
            return
        self.server.scene.add_mesh_simple(
            "/shell",
            shell.vertices,
            shell.faces,
            color=(255, 150, 0),
            opacity=0.25,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )

    # ------------------------------------------------------------------------------ preview

    def _field_points(self, session: Session) -> np.ndarray:
        """The cloud the field is built from, as eval's planner makes it: the table top left to
        the support term, and the neutral points (around the hand, and within the target border
        of each attractor) taken out. Clicks and the view keep every point."""
        assert self.world is not None
        targets = [np.asarray(a.position) for a in session.attractors]
        self.field_view = split_cloud(
            self.cloud,
            field_floor(self.world),
            self.world.ee_pose()[0],
            self.world.joint_state()[1] < HOLD_OPENING,
            session.neutral,
            targets,
        )
        self._draw_field_points()
        return self.field_view.repulsive

    def _draw_field_points(self) -> None:
        session = self.session
        targets = [np.asarray(a.position) for a in session.attractors]
        visible = bool(self.scene_panel.show_field_points.value)
        draw_field_points(self.server.scene, self.field_view, targets, session.freeze, visible)

    def _compute_and_draw(self) -> None:
        if self.world is None:
            return
        with self.store.lock:
            session = self.session
        config = session.guidance_config()
        robot = robot_model(self.world.scene)
        self.arm_spheres = arm_sphere_view(robot, *self.world.joint_state())
        if self.device != "cpu":
            robot = robot_model(self.world.scene, self.device)
        context = self.policy.prepare(observe(self.world))
        self.field_cloud = self._field_points(session)
        # Rebuilt only when the field's cloud (its occupancy) or box changed: a slider, a weight or
        # a repeller leaves the distance transform as it was.
        cloud = self.field_cloud if len(self.field_cloud) else None
        field = self._fields.build(config, cloud, device=self.device)
        self._field_cache = (None, field)
        preview = compute_preview(
            self.policy,
            robot,
            context,
            config,
            self.field_cloud,
            session.samples,
            field,
            support_height=table_top(self.world),
        )
        self.preview = preview
        self._draw_preview()
        if self._failed:  # working again: the error's status line has served
            self._failed = False
            self.execution.status.content = "Ready."

    # ------------------------------------------------------------------------------ drawing
    def _view_options(self) -> ViewOptions:
        """How the Watch, Views and Execute folders say a preview is shown."""
        return ViewOptions(
            step=int(self.watch.step_slider.value),
            sample=self.execution.sample_dropdown.value,
            waypoint=int(self.watch.ghost_slider.value),
            weighted=bool(self.views.plot_weighted.value),
            spheres_at=self.views.spheres_at.value,
        )

    def picked(self, preview: Preview) -> int:
        """The sample to show and execute: the one chosen in the GUI, else the lowest energy."""
        return picked_sample(preview, self.execution.sample_dropdown.value)

    def _draw_preview(self) -> None:
        preview = self.preview
        if preview is None:
            return
        with self.painter.lock, self.server.atomic():
            self.painter.paint(preview_drawing(preview, self._view_options(), self.arm_spheres))
        self.previews += 1
        self.last_sent = time.perf_counter()
        self._draw_shell()
        if self.views.show_slice.value:  # the field may have changed with the preview
            self._draw_slice()

    def _draw_step(self) -> None:
        with self.painter.lock:  # the step slider and the worker both draw
            preview = self.preview
            if preview is not None:
                options = self._view_options()
                self.painter.paint_step(step_drawing(preview, options.step, options.weighted))

    def _draw_ghost(self) -> None:
        """The picked sample's arm at one waypoint of its path (the slider walks along it)."""
        preview = self.preview
        if preview is None:
            return
        options = self._view_options()
        sample = sample_drawing(preview, options, self.arm_spheres)
        with self.painter.lock:
            self.painter.paint_ghost(sample)
            if options.spheres_at == SPHERES_AT[0]:
                self.painter.paint_spheres(sample.spheres)

    def _draw_spheres(self) -> None:
        """The collision spheres at the ghost's pose (the picked sample's waypoint) or the arm's."""
        preview, options = self.preview, self._view_options()
        if preview is not None:
            spheres = sample_drawing(preview, options, self.arm_spheres).spheres
        else:
            spheres = self.arm_spheres if options.spheres_at == SPHERES_AT[1] else None
        self.painter.paint_spheres(spheres)

    def _draw_energy_plot(self) -> None:
        """The energy plot, weighted or not, with its marker at the step slider's step."""
        preview = self.preview
        if preview is not None:
            options = self._view_options()
            self.painter.paint_plot(energy_plot(preview, options.step, options.weighted))

    def _draw_candidates(self) -> None:
        preview = self.preview
        if preview is not None:
            self.painter.paint_candidates(sample_drawing(preview, self._view_options()))

    def request_slice(self) -> None:
        """The slice queries the field (torch): on the worker, the newest request winning."""
        self.worker.submit(self._draw_slice, key="slice")

    def _draw_slice(self) -> None:
        view = None
        field = self._cached_field()
        box = self.session.field
        self.views.set_box(box.lower, box.upper)  # an import may have changed it; fits the slider
        if self.views.show_slice.value and field is not None:
            top = 2.0 * self.session.knobs.barrier
            position = float(self.views.slice_position.value)
            view = field_slice(field, box.lower, box.upper, self.views.axis, position, top)
        with self.painter.lock:
            self.views.draw_slice(self.server.scene, view)

    def _wire_views(self) -> None:
        v = self.views
        v.show_spheres.on_update(lambda _: self._draw_spheres())
        v.spheres_at.on_update(lambda _: self._draw_spheres())
        v.show_total.on_update(lambda _: self._draw_step())
        v.plot_weighted.on_update(lambda _: self._draw_energy_plot())
        v.show_slice.on_update(lambda _: self.request_slice())
        v.slice_axis.on_update(lambda _: self.request_slice())
        v.slice_position.on_update(lambda _: self.request_slice())
        v.show_candidates.on_update(lambda _: self._draw_candidates())

    def _worker_failed(self, error: Exception) -> None:
        """Every failed worker request: a notification in each tab and the status line."""
        message = f"{type(error).__name__}: {error}"
        self._failed = True
        self.execution.status.content = f"**Failed**: {message}"
        self.notify("Studio error", message, error=True)

    # ------------------------------------------------------------------------------ execution
    def _set_busy(self, busy: bool) -> None:
        self.execution.set_busy(busy)
        self.scene_panel.set_busy(busy)

    def execute(self, count: int) -> None:
        self._set_busy(True)
        self.execution.status.content = f"Executing {count} actions…"
        self._run(lambda: self._execute_job(count, chunks=1))

    def rollout(self, chunks: int) -> None:
        """Eval's closed-loop episode in the studio's world, reset to the scene's start first."""
        self._set_busy(True)
        self.execution.status.content = (
            f"Rollout of up to {chunks} chunks: the world is reset to the scene's start…"
        )
        self._run(lambda: self._rollout_job(chunks))

    def _show_contacts(self, contacts: list[Any]) -> None:
        if contacts:
            markers = np.array([ct.position for ct in contacts])
            self.server.scene.add_point_cloud("/contacts", markers, (255, 0, 0), point_size=0.02)

    def _rollout_job(self, chunks: int) -> None:
        """studio.rollout.run_episode with studio.planner.GuidedPlanner, as eval runs it: each
        re-plan perceives the world again (moved objects, the dynamic obstacle, demo progress)."""
        try:
            with self.store.lock:
                session = self.session
            self._reset_world()  # the scene's start state: the same episode as eval's
            world = self.world
            assert world is not None
            planner = GuidedPlanner(self.policy, session.guidance_config())
            contacts: list[Any] = []
            executed: list[np.ndarray] = []
            clearance = [CLEARANCE_RANGE]

            def on_action(report: StepReport) -> None:
                executed.append(np.concatenate([report.q, [report.finger]]))
                self.urdf.update_cfg(executed[-1])
                contacts.extend(report.contacts)
                self._show_contacts(contacts)
                clearance[0] = min(clearance[0], robot_clearance(world))
                time.sleep(self.animation_delay)

            result = run_episode(
                world.scene,
                session.knobs.seed,
                self.policy,
                planner,
                world=world,
                on_action=on_action,
                max_replans=chunks,
                device=self.device,
            )
            self.last_rollout = (result, np.array(executed).reshape(-1, 8))
            self.report = episode_report(result, clearance[0])
            self._failed = False  # the report replaces an earlier error's status line
            self.execution.status.content = self.report
            self._capture()  # objects moved: the next preview sees where they are now
            self._compute_and_draw()
        finally:
            self._set_busy(False)

    def _execute_job(self, count: int, chunks: int) -> None:
        try:
            assert self.world is not None
            contacts = []
            for c in range(chunks):
                if c > 0 or self.preview is None:
                    self._compute_and_draw()
                assert self.preview is not None
                chunk = self.preview.chunks[
                    self.picked(self.preview) if c == 0 else self.preview.chosen
                ]
                for action in chunk[:count]:
                    report = self.world.apply(action)
                    self.urdf.update_cfg(np.concatenate([report.q, [report.finger]]))
                    contacts.extend(report.contacts)
                    self._show_contacts(contacts)
                    time.sleep(self.animation_delay)
                if self.world.success():
                    break
            safe = not contacts
            success = self.world.success()
            bodies = sorted({ct.body for ct in contacts})
            safety = "safe" if safe else "contact with " + ", ".join(bodies)
            self.report = f"success: {'yes' if success else 'no'}; safety: {safety}"
            self._failed = False  # the report replaces an earlier error's status line
            self.execution.status.content = self.report
            self._compute_and_draw()
        finally:
            self._set_busy(False)

    def _show_import(self) -> None:
        """An imported session: its fields' gizmos, the widgets, its paths."""
        self.fields.sync()
        self.paths.draw()

    # ------------------------------------------------------------------------------ aliases
    # Names that callers outside the app's own tests use (the studio bench, the browser test).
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
        if self.world is not None:
            self.world.close()
