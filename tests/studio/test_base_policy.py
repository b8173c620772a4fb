"""The bundled base policy: it loads, samples deterministically, round-trips, and in closed loop
picks the cube of an empty scene."""

from __future__ import annotations

from pathlib import Path

import pybullet as pb
import pytest
import torch

from energies import FlowPolicy, JointPositionDecoder, Panda, sample
from studio.control.rollout import run_episode
from studio.policies.checkpoint import BUNDLED, checkpoint_meta, load_policy, save_policy
from studio.policies.modes import MODE_SIZE
from studio.policies.observation import OBSERVATION_DIM, observe
from studio.policies.yaw_target import YAW_SIZE
from studio.sim.scene import load_named
from studio.sim.world import World


@pytest.fixture(scope="module")
def policy():
    return load_policy()


def test_bundled_checkpoint_is_small_and_describes_its_training(policy) -> None:
    """A few MB, the protocol's spec, the observation with a mode and the remaining turn as
    input (a one-hot of object slot, grasp face and the front reach; the turn's sine and cosine),
    and the training record `omniguide train` wrote."""
    assert BUNDLED.stat().st_size < 8e6
    assert isinstance(policy, FlowPolicy)
    assert (policy.spec.horizon, policy.spec.action_dim) == (16, 8)
    assert policy.conditioned and policy.knows_front and policy.yaw_target
    assert policy.network.shape.observation_dim == OBSERVATION_DIM + MODE_SIZE + YAW_SIZE
    meta = checkpoint_meta()
    assert meta["episodes"] > 100 and meta["final_loss"] < meta["first_loss"]


def test_sampling_is_seeded(policy) -> None:
    """The same generator seed gives the same chunk; another seed another chunk."""
    with World(load_named("single_pick", 3)) as world:
        context = policy.prepare(observe(world))
    decoder = JointPositionDecoder(Panda(), policy.unnormalizer(context))

    def chunk(seed: int) -> torch.Tensor:
        generator = torch.Generator().manual_seed(seed)
        return sample(policy, decoder, None, context, 2, generator=generator).actions

    assert torch.equal(chunk(5), chunk(5))
    assert not torch.allclose(chunk(5), chunk(6))


def test_checkpoint_round_trip_is_exact(policy, tmp_path: Path) -> None:
    """save then load gives identical parameters and statistics; an existing file is kept."""
    path = tmp_path / "policy.pt"
    save_policy(policy, path, {"note": "copy"})
    again = load_policy(path)
    for (name, a), (_, b) in zip(
        policy.network.state_dict().items(), again.network.state_dict().items(), strict=True
    ):
        assert torch.equal(a, b), name
    assert torch.equal(policy.action_std, again.action_std)
    with pytest.raises(FileExistsError):
        save_policy(policy, path, {})


def test_bad_checkpoints_give_clear_errors(tmp_path: Path) -> None:
    missing = tmp_path / "none.pt"
    with pytest.raises(FileNotFoundError, match="none.pt"):
        load_policy(missing)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="junk.pt"):
        load_policy(junk)


def test_closed_loop_rollout_picks_the_cube_of_an_empty_scene(policy) -> None:
    """Execute 8 of 16, re-plan: in the obstacle-free single-cube scene the policy lifts the cube
    in at least 2 of 3 seeded episodes (its measured rate is in docs/experiments.md); an episode
    succeeds exactly when the simulator has the cube, after the hold, at least the task's lift
    above where it started."""
    results, heights = [], []
    for seed in (0, 1, 2):
        scene = load_named("single_pick", seed)
        with World(scene) as world:
            cube = world.bodies[scene.task.target]
            start = pb.getBasePositionAndOrientation(cube, physicsClientId=world.client)[0][2]
            results.append(run_episode(scene, seed, policy, world=world))
            end = pb.getBasePositionAndOrientation(cube, physicsClientId=world.client)[0][2]
            heights.append((end - start, scene.task.lift))
    assert sum(r.success for r in results) >= 2, [r.as_dict() for r in results]
    for result, (raised, lift) in zip(results, heights, strict=True):
        assert result.success == (raised >= lift), (result.as_dict(), raised, lift)
        assert result.achieved == ("red_cube" if result.success else None)
