"""The Look-ahead folder on a real viser server (port 0): the list and the paths the server holds
for a mode checkpoint's preview, the toggle, a rollout's modes in the report, and an
unconditioned policy with and without the noise look-ahead."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from studio_fixtures import running_studio

import studio as studio_package
from energies.config import load
from studio.app.drawing import segments
from studio.app.lookahead_panel import CHOSEN, OTHERS, THICK, THIN
from studio.app.lookahead_view import NOTHING, energy_colours, mode_label
from studio.policies.checkpoint import BUNDLED, UNCONDITIONED, load_policy

SCENE, SEED = "multi_choice", 3
CONFIG = Path(studio_package.__file__).parent / "eval" / "configs" / "collision.json"


@pytest.fixture(scope="module", autouse=True)
def restored_torch_threads() -> Iterator[None]:
    threads = torch.get_num_threads()  # the studio sets one thread
    yield
    torch.set_num_threads(threads)


def test_a_mode_checkpoints_lookahead_is_listed_drawn_toggled_and_reported(tmp_path):
    policy = load_policy(BUNDLED.with_name("modes_mlp.pt"))
    with running_studio(
        policy, tmp_path / "s.json", idle_timeout=180, scene=SCENE, seed=SEED
    ) as app:
        preview, panel = app.preview, app.lookahead
        assert preview is not None and preview.mode_scores is not None
        view = panel.view
        assert view is not None and view.kind == "mode"
        assert view.labels[view.chosen] == mode_label(preview.mode)
        # the list the page shows: every mode's energy, the planner's, the chosen one marked
        for label, energy in zip(view.labels, view.energies, strict=True):
            assert f"{label}: {energy:.2f}" in panel.text.content
        shown = {
            m: float(view.energies[view.labels.index(mode_label(m))]) for m in preview.mode_scores
        }
        assert shown == preview.mode_scores
        assert f"**{mode_label(preview.mode)}: " in panel.text.content
        # the paths the server holds: the chosen one thick in its energy's colour, the others thin
        colours = energy_colours(view.energies)
        chosen, others = panel.lines[CHOSEN], panel.lines[OTHERS]
        np.testing.assert_allclose(chosen.points, segments(view.paths[view.chosen]), atol=1e-6)
        assert (chosen.colors == colours[view.chosen]).all() and chosen.thickness == THICK
        rest = [g for g in range(len(view.labels)) if g != view.chosen]
        expected = np.concatenate([segments(view.paths[g]) for g in rest])
        np.testing.assert_allclose(others.points, expected, atol=1e-6)
        assert others.thickness == THIN
        per = len(segments(view.paths[0]))
        assert (others.colors[per * (len(rest) - 1)] == colours[rest[-1]]).all()

        panel.show.value = False  # as a click in the page sets it
        assert panel.lines == {} and "(chosen)" in panel.text.content  # the list stays
        panel.show.value = True
        assert set(panel.lines) == {CHOSEN, OTHERS}

        app.animation_delay = 0.0
        app.rollout(3)
        assert app.worker.wait_idle(180) and app.last_rollout is not None, app.report
        result = app.last_rollout[0]
        assert [m["step"] for m in result.modes] == [0, 8, 16]
        assert tuple(result.modes[0]["mode"]) == preview.mode  # the preview's mode, first
        planned = "; ".join(f"{m['step']} → {mode_label(tuple(m['mode']))}" for m in result.modes)
        assert f"Mode per re-plan (step → mode): {planned}" in app.report
        switched = "Mode switches: none" if not result.switches else "Mode switches: at step"
        assert switched in app.report


def test_an_unconditioned_policy_has_nothing_to_look_ahead_until_the_noise_lookahead_runs(
    tmp_path,
):
    policy = load_policy(UNCONDITIONED)
    with running_studio(policy, tmp_path / "s.json", scene="single_pick", seed=3) as app:
        assert app.lookahead.view is None and app.lookahead.text.content == NOTHING
        assert app.lookahead.lines == {}
        config = load(CONFIG)
        config = replace(
            config,
            sampler=replace(config.sampler, init_selection=True, init_lookahead=True),
        )
        assert app.config.import_config_text(json.dumps(config.to_json()), "look.json")
        assert app.worker.wait_idle(180)
        preview, view = app.preview, app.lookahead.view
        assert preview is not None and view is not None and view.kind == "noise"
        assert preview.candidate_energies is not None
        # the candidates of the lowest-energy sample, as the sampler scored and kept them
        energies = preview.candidate_energies[preview.chosen]
        np.testing.assert_array_equal(view.energies, energies)
        assert view.chosen == int(np.argmin(energies)) and len(view.labels) == len(energies)
        assert f"**noise {view.chosen + 1}: {energies[view.chosen]:.2f} (chosen)**" in (
            app.lookahead.text.content
        )
