"""What a click in the scene does: a point of the wrist path being drawn, else what the Fields
folder's click mode says, on the cloud point under the cursor (an attractor or a repeller dropped
there, or the object the point belongs to marked task-relevant)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import viser

from studio.app.fields_panel import FieldsPanel, ray_hit
from studio.app.paths_panel import PathsPanel
from studio.app.stage import Stage


def scene_click(
    event: viser.SceneClickEvent,
    paths: PathsPanel,
    fields: FieldsPanel,
    stage: Stage,
    mark_relevant: Callable[[str], None],
) -> None:
    if paths.drawing is not None:  # a drawn point lies at the height slider's z
        paths.draw_point(event.ray_origin, event.ray_direction)
        return
    mode = fields.click_mode.value
    if mode == "does nothing":
        return
    index = ray_hit(stage.cloud, event.ray_origin, event.ray_direction)
    if index is None:
        return
    hit = stage.cloud[index].astype(np.float64)
    if mode == "drops attractor":
        fields.add_attractor(tuple(hit))
    elif mode == "drops repeller":
        fields.add_repeller(tuple(hit), 0.05)
    elif mode == "marks relevant" and stage.cloud_ids is not None and stage.world is not None:
        body = int(stage.cloud_ids[index])
        names = [n for n, b in stage.world.bodies.items() if b == body]
        if names:
            mark_relevant(names[0])
