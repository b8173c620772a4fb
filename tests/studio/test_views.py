"""The reference viewer's views as values (studio.app.views), without viser.

A joint-space policy with an exact Gaussian flow stands in for the bundled one, so a preview takes
well under a second; the robot model is float64 so gradients compare to 1e-6.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pybullet as pb
import pytest
import torch
from scipy.spatial import cKDTree

from energies import PolicySpec, sample
from energies.config import FieldConfig, RepellerConfig, build_field, build_guidance
from energies.robot import READY_Q, Panda, read_collision_spheres
from energies.trajectory import RobotTrajectory
from studio.app.preview import compute_preview, decoder_for
from studio.app.state import Attractor, Knobs, Session
from studio.app.views import (
    COLOUR_STOPS,
    GROUP_COLOURS,
    PLOT_SCALES,
    arm_sphere_view,
    arrow_points,
    candidate_segments,
    chosen_candidate,
    distance_colours,
    energy_plot,
    field_slice,
    ghost_sphere_view,
    total_gradient,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")
SUPPORT_Z = 0.0  # the support plane's height for the default support term


class GaussianJointPolicy:
    """The exact flow of joint chunks a ~ N(μ, s²): x_τ = τ a + (1 − τ) n, so
    v = μ + (τ s² − (1 − τ)) / (τ² s² + (1 − τ)²) · (x − τ μ); μ sweeps the arm forward."""

    def __init__(self, horizon: int = 6, spread: float = 0.15) -> None:
        self.spec = PolicySpec(horizon, 8, "joint_position", 4)
        sweep = torch.linspace(0.0, 0.4, horizon, dtype=torch.float64)
        mu = torch.tensor([*READY_Q, 0.04], dtype=torch.float64).repeat(horizon, 1)
        mu[:, 0] += sweep
        mu[:, 1] += 0.5 * sweep
        self.mu, self.spread = mu, spread

    def prepare(self, observation: Any) -> Any:
        return observation

    def velocity(self, actions: torch.Tensor, tau: torch.Tensor, context: Any) -> torch.Tensor:
        t = tau.to(actions).view(-1, 1, 1)
        s2, mu = self.spread**2, self.mu.to(actions)
        return mu + (t * s2 - (1 - t)) / (t * t * s2 + (1 - t) ** 2) * (actions - t * mu)


def _config(**sampler: Any):
    session = Session(
        attractors=(Attractor("a1", (0.45, 0.25, 0.35), 0.15, True),),
        repellers=(RepellerConfig("r1", (0.5, 0.0, 0.45), 0.08),),
        knobs=Knobs(steps=4, candidates=5, collision_weight=2.0, barrier=0.2),
    )
    config = session.guidance_config()
    return replace(config, sampler=replace(config.sampler, **sampler))


@pytest.fixture(scope="module")
def robot() -> Panda:
    return Panda(dtype=torch.float64)


@pytest.fixture(scope="module")
def policy() -> GaussianJointPolicy:
    return GaussianJointPolicy()


@pytest.fixture(scope="module")
def preview(robot, policy):
    config = _config(init_steps=4)  # as many selection steps as denoising steps (see below)
    return compute_preview(policy, robot, None, config, None, 3, support_height=SUPPORT_Z)


# ----------------------------------------------------------------------------- total gradient
def test_the_total_gradient_is_the_sum_of_the_terms_and_the_gradient_of_the_summed_energy(
    robot, policy, preview
):
    total = total_gradient(preview)
    np.testing.assert_array_equal(total, sum(preview.gradients.values()))
    moving = [n for n, g in preview.gradients.items() if np.abs(g).max() > 1e-3]
    assert {"collision", "a1", "a1:orientation"} <= set(moving)  # every term moves the sample

    # Independently: the same guided pass again, then autograd of Σ λ_i L_i (one backward of
    # the summed energy, not a sum of per-term gradients) at each step's waypoints and spheres.
    config = _config(init_steps=4)
    field = build_field(config, None)
    guidance = build_guidance(config, field, SUPPORT_Z)
    generator = torch.Generator().manual_seed(config.seed)
    noise = torch.randn((3, 5, policy.spec.horizon, 8), generator=generator)
    decoder = decoder_for(policy, robot, None)
    run = sample(policy, decoder, guidance, None, 3, config.sampler, noise=noise, trace=True)
    assert len(run.trace) == len(total)
    for k, step in enumerate(run.trace):
        t = step.trajectory
        ee = t.ee_pos.clone().requires_grad_(True)
        centres = t.sphere_centres.clone().requires_grad_(True)
        leaf = RobotTrajectory(ee, t.ee_rot, centres, t.sphere_radii, t.gripper)
        g_ee, g_c = torch.autograd.grad(guidance(leaf).total.sum(), (ee, centres))
        expected = (g_ee + g_c.sum(dim=2)).numpy()
        assert np.abs(expected).max() > 1.0
        np.testing.assert_allclose(total[k], expected, rtol=0, atol=1e-6)


def test_arrows_point_down_the_gradient_and_are_capped():
    start = np.zeros((3, 3))
    gradient = np.array([[1.0, 0.0, 0.0], [0.0, -100.0, 0.0], [0.0, 0.0, 0.0]])
    points = arrow_points(start, gradient)
    np.testing.assert_allclose(points[0, 1], [-0.02, 0.0, 0.0])  # 2 cm per unit, downhill
    np.testing.assert_allclose(points[1, 1], [0.0, 0.08, 0.0])  # capped at 8 cm
    np.testing.assert_array_equal(points[2, 1], [0.0, 0.0, 0.0])


# ----------------------------------------------------------------------------- spheres
def test_spheres_ride_on_the_links_pybullet_places_and_are_coloured_by_group():
    from studio.control.rollout import robot_model
    from studio.sim.scene import load_named
    from studio.sim.world import World

    scene = load_named("tabletop", 0)
    world = World(scene)
    try:
        q = np.asarray(READY_Q) + np.array([0.3, -0.2, 0.1, 0.4, -0.3, 0.2, 0.5])
        world.set_configuration(q, 0.02)
        view = arm_sphere_view(robot_model(scene), q, 0.02)
        index = {name: i for i, name in world.link_names.items()}
        rows = [
            (link, row) for link, spheres in read_collision_spheres().items() for row in spheres
        ]
        assert len(rows) == len(view.centres) == 61
        checked = 0
        for s, (link, (x, y, z, r)) in enumerate(rows):
            assert view.radii[s] == pytest.approx(r)
            assert tuple(view.colours[s]) == GROUP_COLOURS[view.groups[s]]
            if link == "panda_link0":  # pybullet's base pose is its inertial frame, not link0's
                continue
            state = pb.getLinkState(
                world.robot,
                index[link],
                computeForwardKinematics=True,
                physicsClientId=world.client,
            )
            rotation = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
            expected = np.array(state[4]) + rotation @ np.array([x, y, z])
            np.testing.assert_allclose(view.centres[s], expected, atol=2e-4)
            checked += 1
        assert checked > 40
    finally:
        world.close()
    counts = {g: view.groups.count(g) for g in GROUP_COLOURS}
    spheres = read_collision_spheres()
    assert counts["fingers"] == len(spheres["panda_leftfinger"]) + len(spheres["panda_rightfinger"])
    assert counts["hand"] == len(spheres["panda_hand"])
    assert counts["wrist"] == len(spheres["panda_link6"]) + len(spheres["panda_link7"])


def test_ghost_spheres_are_the_decoders_at_the_ghosts_pose(robot, preview):
    for sample_index, waypoint in ((0, 0), (2, 5), (1, 3)):
        ghost = ghost_sphere_view(preview, sample_index, waypoint)
        chunk = preview.chunks[sample_index, waypoint]  # what the ghost mesh shows
        arm = arm_sphere_view(robot, chunk[:7], float(chunk[7]))
        np.testing.assert_allclose(ghost.centres, arm.centres, atol=1e-6)
    far = ghost_sphere_view(preview, 0, 5).centres - ghost_sphere_view(preview, 0, 0).centres
    assert np.linalg.norm(far, axis=1).max() > 0.05  # the path moves the arm


# ----------------------------------------------------------------------------- field slice
def test_slice_colours_are_the_fields_distance_and_the_clouds_nearest_point():
    rng = np.random.default_rng(1)
    box = rng.uniform([0.3, -0.1, 0.0], [0.5, 0.1, 0.25], (4000, 3))
    post = rng.uniform([0.7, 0.2, 0.0], [0.75, 0.25, 0.4], (1000, 3))
    cloud = np.concatenate([box, post]).astype(np.float32)
    repeller = RepellerConfig("r2", (0.2, -0.3, 0.2), 0.05)
    voxel = 0.01
    config = replace(
        _config(),
        field=FieldConfig(voxel, (0.0, -0.5, 0.0), (1.0, 0.5, 0.6)),
        repellers=(repeller,),
    )
    field = build_field(config, cloud)
    top = 0.3
    view = field_slice(field, config.field.lower, config.field.upper, "z", 0.2, top, 0.02)
    assert np.all(view.points[:, 2] == 0.2)
    assert view.points[:, 0].min() == 0.0 and view.points[:, 0].max() == pytest.approx(1.0)
    assert view.points[:, 1].min() == -0.5 and view.points[:, 1].max() == pytest.approx(0.5)
    with torch.no_grad():
        queried = field(torch.from_numpy(view.points.astype(np.float32))).numpy()
    np.testing.assert_array_equal(view.distance, queried.astype(np.float64))
    np.testing.assert_array_equal(view.colours, distance_colours(queried, top))
    # brute force: the nearest cloud point, or the repeller's surface (signed), whichever is nearer
    nearest = cKDTree(cloud).query(view.points)[0]
    sphere = np.linalg.norm(view.points - np.array(repeller.centre), axis=1) - repeller.radius
    truth = np.minimum(nearest, sphere)
    error = np.abs(view.distance - truth)
    assert error.max() <= (np.sqrt(3) + 1) * voxel  # EDT over voxel centres, trilinear, box edge
    assert np.median(error) < voxel / 2
    assert view.distance.min() < 0.01 and view.distance.max() > top  # the map's whole range
    inside = sphere < 0
    assert inside.any() and np.all(view.distance[inside] < 0)  # the repeller is signed


def test_distance_colours_run_from_dark_at_contact_to_yellow_at_the_top():
    colours = distance_colours(np.array([-0.1, 0.0, 0.15, 0.3, 2.0]), 0.3)
    np.testing.assert_array_equal(colours[0], COLOUR_STOPS[0])  # inside: the contact colour
    np.testing.assert_array_equal(colours[1], COLOUR_STOPS[0])
    np.testing.assert_array_equal(colours[2], COLOUR_STOPS[2])  # the barrier d, half way
    np.testing.assert_array_equal(colours[3], COLOUR_STOPS[-1])
    np.testing.assert_array_equal(colours[4], COLOUR_STOPS[-1])


# ----------------------------------------------------------------------------- energy plot
@pytest.mark.parametrize("step", [0, 2, 3])
def test_energy_plot_marks_the_step_and_says_weighted_or_not(preview, step):
    names = list(preview.energies)
    order = np.r_[np.arange(step + 1), step, np.arange(step + 1, len(preview.taus))]
    for weighted in (False, True):
        plot = energy_plot(preview, step, weighted)
        x, *curves, marker = plot.data
        np.testing.assert_array_equal(x, order)
        labels = [s["label"] for s in plot.series[1:-1]]
        for name, values, label in zip(names, curves, labels, strict=False):
            factor = preview.weights[name] if weighted else 1.0
            np.testing.assert_allclose(values, factor * preview.energies[name][order])
            assert label == f"{name} {'λ·L' if weighted else 'L'}"
        if weighted:
            assert labels[-1] == "total Σ λ·L"
            expected = sum(preview.weights[n] * preview.energies[n] for n in names)
            np.testing.assert_allclose(curves[-1], expected[order])
            assert "weighted energy λ·L" in plot.title and "unweighted" not in plot.title
        else:
            assert len(curves) == len(names) and "unweighted energy L" in plot.title
        drawn = np.flatnonzero(np.isfinite(marker))
        np.testing.assert_array_equal(drawn, [step, step + 1])
        assert x[step] == x[step + 1] == step  # a vertical segment at the current step
        assert (marker[step], marker[step + 1]) == (0.0, 1.0)  # the height of its own scale
        assert plot.series[-1]["label"] == f"step {step}"
        assert PLOT_SCALES[plot.series[-1]["scale"]]["range"] == [0.0, 1.0]
        assert all("scale" not in s for s in plot.series[:-1])  # NaN stays off the energies' scale
        assert len(plot.series) == len(plot.data)


# ----------------------------------------------------------------------------- best-of-N
def test_candidates_are_what_selection_scored_and_the_chosen_one_started_the_pass(preview):
    assert preview.candidate_paths is not None and preview.candidate_paths.shape[:2] == (3, 5)
    # With init_steps = steps, the chosen candidate's clean estimate is the end of the unguided
    # pass from the same (selected) noise: the last step's Tweedie estimate A + (1 − τ) v.
    unguided_end = preview.unguided_paths[-1]
    for b in range(3):
        best = chosen_candidate(preview, b)
        assert best == int(np.argmin(preview.candidate_energies[b]))
        paths = preview.candidate_paths[b]
        gap = np.abs(paths - unguided_end[b]).max(axis=(1, 2))
        np.testing.assert_allclose(paths[best], unguided_end[b], atol=1e-5)
        assert np.all(np.delete(gap, best) > 1e-3)  # the others are other paths
        others, chosen = candidate_segments(preview, b)
        np.testing.assert_array_equal(chosen[:, 0], paths[best, :-1])
        np.testing.assert_array_equal(chosen[:, 1], paths[best, 1:])
        assert others.shape == (4 * (paths.shape[1] - 1), 2, 3)


def test_no_candidates_without_selection(robot, policy):
    config = _config(init_selection=False)
    plain = compute_preview(policy, robot, None, config, None, 2, support_height=SUPPORT_Z)
    assert plain.candidate_paths is None and candidate_segments(plain, 0) is None
