"""Drawing a preview as values (studio.app.drawing), without viser: a hand-made preview in, the
segments, colours, arrows, ghost joints, spheres and labels out."""

from __future__ import annotations

import numpy as np

from studio.app.drawing import (
    ACTIVE_PATH_COLOUR,
    PATH_COLOUR,
    SAMPLE_COLOURS,
    ViewOptions,
    energy_text,
    path_lines,
    picked_sample,
    preview_drawing,
    sample_drawing,
    step_drawing,
    timing_text,
)
from studio.app.preview import Preview
from studio.app.state import Session, WristTrack
from studio.app.views import ARROW_SCALE, GROUP_COLOURS, SPHERES_AT, TERM_COLOURS, sphere_view

K, B, H, S, N = 3, 5, 4, 2, 3  # steps, samples, horizon, spheres, candidates


def _preview(selection: bool = True) -> Preview:
    rng = np.random.default_rng(0)
    guided = rng.uniform(-0.5, 0.5, (K, B, H, 3))
    return Preview(
        taus=np.linspace(0.0, 1.0, K, endpoint=False),
        guided_paths=guided,
        unguided_paths=guided + 0.1,
        gradients={
            "collision": np.full((K, B, H, 3), 0.5),
            "attractor1": np.arange(K * B * H * 3, dtype=float).reshape(K, B, H, 3) * 0.01,
        },
        energies={"collision": np.array([3.0, 2.0, 1.0]), "attractor1": np.array([4.0, 2.0, 0.5])},
        weights={"collision": 2.0, "attractor1": 5.0},
        final_paths=rng.uniform(-0.5, 0.5, (B, H, 3)),
        final_energy=np.arange(B, dtype=float),
        chosen=3,
        chunks=np.arange(B * H * 8, dtype=float).reshape(B, H, 8),
        final_spheres=rng.uniform(-0.5, 0.5, (B, H, S, 3)),
        sphere_radii=np.array([0.05, 0.02]),
        sphere_links=("panda_link1", "panda_hand"),
        candidate_paths=rng.uniform(-0.5, 0.5, (B, N, H, 3)) if selection else None,
        candidate_energies=np.array([[2.0, 0.5, 1.0]] * B) if selection else None,
    )


def test_the_picked_sample_is_the_chosen_number_else_the_lowest_energy():
    preview = _preview()
    assert picked_sample(preview, "lowest energy") == 3
    assert picked_sample(preview, "2") == 1
    assert picked_sample(preview, str(B)) == B - 1
    assert picked_sample(preview, str(B + 1)) == 3  # fewer samples than offered: the lowest


def test_a_step_draws_every_sample_its_arrows_their_total_and_the_plot_marker():
    preview = _preview()
    step = step_drawing(preview, 1, weighted=False)
    assert step.step == 1
    # sample b's segments are its waypoints h -> h+1, in sample order
    guided = preview.guided_paths[1]
    assert step.guided.shape == (B * (H - 1), 2, 3)
    np.testing.assert_array_equal(step.guided[: H - 1, 0], guided[0, :-1])
    np.testing.assert_array_equal(step.guided[: H - 1, 1], guided[0, 1:])
    np.testing.assert_array_equal(step.guided[-1], guided[-1, -2:])
    np.testing.assert_array_equal(step.unguided[0], preview.unguided_paths[1, 0, :2])
    # a colour per sample, in turn (the fifth sample has the first's)
    per_sample = step.guided_colours[:, 0].reshape(B, H - 1, 3)
    for b in range(B):
        assert (per_sample[b] == SAMPLE_COLOURS[b % len(SAMPLE_COLOURS)]).all()
    assert (step.guided_colours[:, 0] == step.guided_colours[:, 1]).all()
    # collision's gradient 0.5 on every axis: descent arrows of −0.5·ARROW_SCALE from each waypoint
    points, colour = step.arrows["collision"]
    assert colour == TERM_COLOURS["collision"]
    np.testing.assert_allclose(points[:, 0], guided.reshape(-1, 3))
    np.testing.assert_allclose(points[:, 1] - points[:, 0], -0.5 * ARROW_SCALE)
    assert step.arrows["attractor1"][1] == TERM_COLOURS["attractor"]
    # the total is the sum of the two terms' gradients at that step (short enough not to cap)
    total = preview.gradients["collision"][1] + preview.gradients["attractor1"][1]
    length = np.linalg.norm(total.reshape(-1, 3), axis=1)
    uncapped = length * ARROW_SCALE < 0.08
    assert uncapped.sum() > 3
    np.testing.assert_allclose(
        (step.total[:, 1] - step.total[:, 0])[uncapped],
        -ARROW_SCALE * total.reshape(-1, 3)[uncapped],
    )
    # the plot's marker (last series) is drawn at x = 1 only, its energies unweighted
    assert list(np.flatnonzero(np.isfinite(step.plot.data[-1]))) == [1, 2]
    assert step.plot.data[0][1] == step.plot.data[0][2] == 1.0
    np.testing.assert_array_equal(step.plot.data[1], [3.0, 2.0, 2.0, 1.0])
    assert "unweighted" in step.plot.title


def test_a_step_past_the_last_is_the_last_and_weighting_multiplies_by_lambda():
    preview = _preview()
    step = step_drawing(preview, 99, weighted=True)
    assert step.step == K - 1
    np.testing.assert_array_equal(step.unguided[0], preview.unguided_paths[K - 1, 0, :2])
    np.testing.assert_array_equal(step.plot.data[1], 2.0 * np.array([3.0, 2.0, 1.0, 1.0]))
    np.testing.assert_array_equal(step.plot.data[2], 5.0 * np.array([4.0, 2.0, 0.5, 0.5]))
    assert step.plot.series[-2]["label"] == "total Σ λ·L"


def test_the_sample_drawing_puts_the_ghost_and_its_spheres_at_the_waypoint():
    preview = _preview()
    sample = sample_drawing(preview, ViewOptions(sample="2", waypoint=3))
    assert sample.picked == 1
    np.testing.assert_array_equal(sample.ghost, preview.chunks[1, 2])  # waypoint 3 is index 2
    np.testing.assert_array_equal(sample.chosen[:, 0], preview.final_paths[1, :-1])
    np.testing.assert_array_equal(sample.chosen[:, 1], preview.final_paths[1, 1:])
    assert sample.spheres is not None and preview.final_spheres is not None
    np.testing.assert_array_equal(sample.spheres.centres, preview.final_spheres[1, 2])
    np.testing.assert_array_equal(sample.spheres.radii, [0.05, 0.02])
    assert sample.spheres.groups == ("arm", "hand")
    assert [tuple(c) for c in sample.spheres.colours] == [
        GROUP_COLOURS["arm"],
        GROUP_COLOURS["hand"],
    ]
    # the selection kept candidate 1 (energy 0.5): it is the chosen one, the other two grey
    assert sample.candidates is not None and preview.candidate_paths is not None
    others, chosen = sample.candidates
    np.testing.assert_array_equal(chosen[:, 0], preview.candidate_paths[1, 1, :-1])
    assert others.shape == ((N - 1) * (H - 1), 2, 3)
    # a waypoint past the horizon is the last one
    last = sample_drawing(preview, ViewOptions(waypoint=16))
    np.testing.assert_array_equal(last.ghost, preview.chunks[3, H - 1])


def test_spheres_at_the_current_arm_are_the_arms_and_no_selection_means_no_candidates():
    preview = _preview(selection=False)
    arm = sphere_view(np.zeros((1, 3)), np.array([0.1]), ("panda_leftfinger",))
    options = ViewOptions(spheres_at=SPHERES_AT[1])
    assert sample_drawing(preview, options, arm).spheres is arm
    assert sample_drawing(preview, options, None).spheres is None
    assert sample_drawing(preview, ViewOptions()).candidates is None


def test_the_whole_drawing_and_its_energy_line():
    preview = _preview()
    drawing = preview_drawing(preview, ViewOptions(step=2, sample="1", waypoint=2))
    assert drawing.steps == K and drawing.step.step == 2 and drawing.sample.picked == 0
    assert drawing.energy_text == energy_text(preview)
    assert drawing.energy_text == (
        "Energies L, unweighted (chosen sample, last step): "
        "collision: 1 (λ·L 2), attractor1: 0.5 (λ·L 2.5)"
    )
    empty = _preview()
    empty.energies = {}
    assert energy_text(empty).endswith(": none")
    preview.timings = {"field": 0.4, "sampling": 61.6, "policy": 20.2, "guidance": 35.5}
    assert timing_text(preview) == "62 ms (policy 20, guidance 36)"
    assert timing_text(empty) == "0 ms"


def test_path_lines_colour_the_active_path():
    session = Session(
        paths={
            "p": WristTrack(((0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.2, 0.1, 0.0))),
            "q": WristTrack(((0.0, 0.0, 0.3), (0.0, 0.1, 0.3))),
        },
        active_path="q",
    )
    lines = path_lines(session)
    segments, colour = lines["p"]
    assert colour == PATH_COLOUR and lines["q"][1] == ACTIVE_PATH_COLOUR
    np.testing.assert_array_equal(
        segments, [[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]], [[0.1, 0.0, 0.0], [0.2, 0.1, 0.0]]]
    )
    assert path_lines(Session()) == {}


def test_a_step_before_the_first_is_the_first():
    preview = _preview()
    drawn = step_drawing(preview, -3, weighted=False)
    assert drawn.step == 0
    np.testing.assert_array_equal(drawn.unguided[0], preview.unguided_paths[0, 0, :2])
    assert list(np.flatnonzero(np.isfinite(drawn.plot.data[-1]))) == [0, 1]
