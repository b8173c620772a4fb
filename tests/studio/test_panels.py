"""The studio's panels on their own: a viser server (port 0) and a session store, no StudioApp, no
policy and no world; each panel is given only what its constructor asks for."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import viser

from studio.app.fields_panel import FieldsPanel, ray_hit
from studio.app.guidance_panel import GuidancePanel
from studio.app.paths_panel import PathsPanel
from studio.app.ranges import KNOB_RANGES
from studio.app.state import Knobs, Session
from studio.app.store import SessionStore


def _refuse(title: str, body: str, error: bool = False) -> None:
    raise AssertionError(f"unexpected notification {title}: {body}")


class Notices(list):
    """A Notify that keeps (title, body, error)."""

    def __call__(self, title: str, body: str, error: bool = False) -> None:
        self.append((title, body, error))


@pytest.fixture()
def server() -> Iterator[viser.ViserServer]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


def test_the_fields_panel_edits_the_fields_through_the_store(server, tmp_path):
    store = SessionStore(Session(), tmp_path / "session.json")
    refreshed: list[Session] = []
    panel = FieldsPanel(
        server.gui, server.scene, store, lambda: refreshed.append(store.session), _refuse
    )
    scene = server.scene
    name = panel.add_attractor((0.5, 0.0, 0.1))
    assert name == "attractor1" and store.session.attractors[0].position == (0.5, 0.0, 0.1)
    assert scene.get_handle_by_name("/fields/attractor1") is not None  # its gizmo
    assert scene.get_handle_by_name("/fields/attractor1/marker") is not None
    assert refreshed and refreshed[-1] == store.session  # every folder was asked to refresh
    panel.refresh(store.session)
    assert panel.field_dropdown.options == ("attractor1",)
    assert panel.field_dropdown.value == name and panel.field_size.value == 0.2
    panel.field_size.value = 0.3  # the slider edits the selected field
    assert store.session.attractors[0].sigma == 0.3
    panel.move_field(name, (0.4, 0.1, 0.2))
    assert store.session.attractors[0].position == (0.4, 0.1, 0.2)
    second = panel.add_repeller((0.45, 0.0, 0.3), 0.05)
    assert second == "repeller1" and store.session.repellers[0].radius == 0.05
    panel.delete_field(name)
    assert store.session.attractors == () and len(store.session.repellers) == 1
    assert scene.get_handle_by_name("/fields/attractor1") is None
    assert scene.get_handle_by_name("/fields/attractor1/marker") is None
    assert SessionStore.open(store.path, ("tabletop",)).session.repellers == store.session.repellers


def test_a_click_ray_hits_the_nearest_cloud_point_along_it():
    cloud = np.array([[1.0, 0.0, 0.0], [2.0, 0.005, 0.0], [0.5, 0.5, 0.0], [-1.0, 0.0, 0.0]])
    assert ray_hit(cloud, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)) == 0  # nearest the camera first
    assert ray_hit(cloud, (1.5, 0.0, 0.0), (2.0, 0.0, 0.0)) == 1  # the one behind is left out
    assert ray_hit(cloud, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)) is None  # nothing within 2 cm
    assert ray_hit(np.zeros((0, 3)), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)) is None
    assert ray_hit(cloud, None, None) is None


def test_the_guidance_panel_sets_and_shows_the_knobs(server):
    store = SessionStore(Session(knobs=Knobs(barrier=0.2, steps=12)))
    panel = GuidancePanel(server.gui, store, _refuse)
    assert panel.sliders["barrier"].value == 0.2 and panel.sliders["steps"].value == 12
    assert set(panel.sliders) == set(KNOB_RANGES)
    panel.sliders["clip"].value = 3.0
    panel.switches["through_policy"].value = True
    panel.samples_slider.value = 6
    knobs = store.session.knobs
    assert (knobs.clip, knobs.through_policy, store.session.samples) == (3.0, True, 6)
    assert isinstance(store.session.knobs.steps, int)
    store.put(Session(knobs=Knobs(barrier=0.3)))  # an import: the panel shows it when asked
    panel.refresh(store.session)
    assert panel.sliders["barrier"].value == 0.3 and panel.sliders["clip"].value == Knobs.clip
    assert panel.switches["through_policy"].value is False


def test_the_paths_panel_adds_activates_and_deletes_paths_through_the_store(server):
    store = SessionStore()
    notices: list[tuple[str, str, bool]] = []
    jobs: list[object] = []
    panel = PathsPanel(
        server.gui,
        server.scene,
        store,
        lambda title, body, error=False: notices.append((title, body, error)),
        jobs.append,
        lambda: None,
        lambda: panel.refresh(store.session),
    )
    name = panel.add_path(np.array([[0.3, 0.0, 0.4], [0.5, 0.0, 0.3]]), np.array([0.0, 0.5]))
    assert name == "path1" and store.session.active_path == name
    assert store.session.paths[name].timestamps == (0.0, 0.5)
    assert panel.path_dropdown.value == name
    assert server.scene.get_handle_by_name(f"/paths/{name}") is not None
    panel.path_dropdown.value = "(none)"  # unchosen in the dropdown: no demo path guides
    assert store.session.active_path is None and name in store.session.paths
    panel.toggle_draw()
    assert panel.draw_point((0.0, 0.0, 1.0), (0.0, 0.0, -1.0)) is not None
    panel.toggle_draw()  # one point is no path
    assert notices[-1][0] == "Path not kept" and notices[-1][2]
    assert set(store.session.paths) == {name}
    panel.delete_path(name)
    assert store.session.paths == {} and server.scene.get_handle_by_name(f"/paths/{name}") is None
    assert jobs == []  # nothing asked of the worker


def test_a_value_typed_out_of_range_is_clamped_before_the_session_sees_it(server, tmp_path):
    """The number box beside a slider sends what was typed (500 in λ collision's [0, 100], −3,
    steps 0) on Enter; the session, its file and its listeners only ever see the clamped value."""
    store = SessionStore(Session(), tmp_path / "session.json")
    seen: list[tuple[float, int]] = []
    store.subscribe(lambda _, after: seen.append((after.knobs.collision_weight, after.knobs.steps)))
    notices = Notices()
    panel = GuidancePanel(server.gui, store, notices)
    weight, steps = panel.sliders["collision_weight"], panel.sliders["steps"]
    weight.value = 500.0  # as a typed value arrives: the handle holds it, then callbacks run
    assert weight.value == 100.0 and store.session.knobs.collision_weight == 100.0
    assert notices == [("λ collision", "500 is outside [0, 100]; set to 100", False)]
    weight.value = -3.0
    steps.value = 0
    assert (store.session.knobs.collision_weight, store.session.knobs.steps) == (0.0, 1)
    assert notices[1:] == [
        ("λ collision", "-3 is outside [0, 100]; set to 0", False),
        ("steps", "0 is outside [1, 30]; set to 1", False),
    ]
    assert seen == [(100.0, 10), (0.0, 10), (0.0, 1)]  # never 500, −3 or 0 steps
    saved = SessionStore.open(store.path, ("tabletop",)).session.knobs
    assert (saved.collision_weight, saved.steps) == (0.0, 1)
    panel.samples_slider.value = 99
    assert store.session.samples == 16 and notices[-1][1] == "99 is outside [1, 16]; set to 16"


def test_a_failing_gui_callback_reaches_the_page(server, tmp_path):
    """viser only prints what a callback raises; the panels report it (here the session file's
    place is taken by a folder, so the store cannot save the change, which it then refuses)."""
    store = SessionStore(Session(), tmp_path / "session.json")
    notices = Notices()
    panel = GuidancePanel(server.gui, store, notices)
    (tmp_path / "session.json").mkdir()
    panel.sliders["barrier"].value = 0.2
    assert store.session.knobs.barrier == Knobs.barrier  # refused, not half made
    ((title, body, error),) = notices
    assert (title, error) == ("barrier d (m) failed", True)
    assert "session.json" in body, body
    panel.switches["through_policy"].value = True
    assert notices[-1][0] == "Gradient through the policy failed"


def _is_guarded(callback: object) -> bool:
    import ast

    return isinstance(callback, ast.Call) and getattr(callback.func, "id", "") == "guarded"


def test_every_gui_callback_of_the_studio_is_guarded():
    """Each on_update / on_click / on_upload registration in studio/app goes through guarded or
    on_number (scene.on_click()(callback) too), so no callback fails unseen; tab_sync's only
    records which input was edited."""
    import ast

    import studio.app as app_package

    unguarded = []
    for path in sorted(Path(app_package.__file__).parent.glob("*.py")):
        if path.name in ("inputs.py", "tab_sync.py"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Call):
                continue
            func = node.func.func if isinstance(node.func, ast.Call) else node.func
            if not isinstance(func, ast.Attribute):
                continue
            if func.attr not in ("on_update", "on_click", "on_upload") or not node.args:
                continue
            if not _is_guarded(node.args[0]):
                unguarded.append(f"{path.name}:{node.lineno}")
    assert unguarded == []
