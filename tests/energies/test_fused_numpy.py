"""The fused step's NumPy path (energies/fused_numpy.py, what a CPU step runs) against its torch
path (energies/fused.py) on the same inputs: energies, Cartesian derivatives and action gradients
to 1e-12 in float64 and 1e-5 in float32, for every term kind, both voxel lookups and all three
entry points (value, gradient, per-term gradients); each with its kinematics and collision loops
in C (energies/fused_native.py) and in NumPy."""

from __future__ import annotations

import gc
import os

import pytest
import torch
from test_fused import KINDS, decoder, random_actions, term_kinds
from torch import Tensor

import energies.field
from energies import (
    AttractorEnergy,
    CollisionEnergy,
    Guidance,
    JointPositionDecoder,
    Panda,
    Term,
    Unnormalizer,
    VoxelDistanceField,
    fused_native,
)
from energies.fused import HOST_MAX_CONFIGURATIONS, FusedGuidance, FusedValue, fuse
from energies.robot import READY_Q

F64 = torch.float64


def same(actual: Tensor | None, expected: Tensor | None, tolerance: float) -> None:
    """Equal to `tolerance` relative to the largest entry (the barrier's steep gradient carries
    float32 rounding of the clearance into a few large entries)."""
    assert (actual is None) == (expected is None)
    if actual is not None and expected is not None:
        assert actual.dtype == expected.dtype
        scale = max(1.0, float(expected.abs().max())) if expected.numel() else 1.0
        torch.testing.assert_close(actual, expected, atol=tolerance * scale, rtol=tolerance)


def same_values(a: FusedValue, b: FusedValue, tolerance: float) -> None:
    same(a.value.total, b.value.total, tolerance)
    assert a.value.terms.keys() == b.value.terms.keys()
    for name in a.value.terms:
        same(a.value.terms[name], b.value.terms[name], tolerance)
        ca, cb = a.cartesian[name], b.cartesian[name]
        same(ca.ee_pos, cb.ee_pos, tolerance)
        same(ca.ee_rot, cb.ee_rot, tolerance)
        same(ca.sphere_centres, cb.sphere_centres, tolerance)
    ta, tb = a.trajectory, b.trajectory
    for x, y in zip(
        (ta.ee_pos, ta.ee_rot, ta.sphere_centres, ta.gripper),
        (tb.ee_pos, tb.ee_rot, tb.sphere_centres, tb.gripper),
        strict=True,
    ):
        same(x, y, tolerance)


@pytest.fixture(params=["c_loops", "numpy_loops"], autouse=True)
def loops(request, monkeypatch):
    """Every test here runs with the C loops and with the NumPy ones."""
    if request.param == "numpy_loops":
        monkeypatch.setattr(fused_native, "_LIBRARY", None)
    elif not fused_native.available():
        message = "the C loops are not built (no C compiler at install?)"
        if os.environ.get("OMNIGUIDE_NATIVE") == "0":
            pytest.skip(message + "; OMNIGUIDE_NATIVE=0 switches them off")
        pytest.fail(message + "; OMNIGUIDE_NATIVE=0 runs without them")
    return request.param


def both_paths(decode: JointPositionDecoder, guidance: Guidance, dtype: torch.dtype):
    host = fuse(decode, guidance, dtype, "cpu")
    torch_path = fuse(decode, guidance, dtype, "cpu", numpy=False)
    assert host is not None and torch_path is not None
    assert host.host is not None and torch_path.host is None
    return host, torch_path


def compare(host: FusedGuidance, reference: FusedGuidance, actions: Tensor, tolerance: float):
    guidance = host.guidance
    weights = {t.name: t.weight for t in guidance.terms}
    a, ga = host.gradient(actions, weights)
    b, gb = reference.gradient(actions, weights)
    same_values(a, b, tolerance)
    same(ga, gb, tolerance)
    names = [t.name for t in guidance.terms]
    a, per_a = host.term_gradients(actions, names)
    b, per_b = reference.term_gradients(actions, names)
    same_values(a, b, tolerance)
    for x, y in zip(per_a, per_b, strict=True):
        same(x, y, tolerance)
    va, vb = host.value(actions), reference.value(actions)
    same(va.total, vb.total, tolerance)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("lookup", ["grid", "corner_table"])
def test_the_numpy_path_equals_the_torch_path_in_float64(kind, seed, lookup, monkeypatch):
    monkeypatch.setattr(
        energies.field, "CORNER_TABLE_AFTER", 0 if lookup == "corner_table" else 10**9
    )
    robot = Panda(dtype=F64)
    decode = decoder(robot, ("mean_std", "min_max", "none")[seed])
    host, reference = both_paths(decode, term_kinds(robot, seed)[kind], F64)
    compare(host, reference, random_actions(seed, spread=0.3 if seed == 2 else 1.0), 1e-12)


@pytest.mark.parametrize("lookup", ["grid", "corner_table"])
def test_the_numpy_path_equals_the_torch_path_in_float32(lookup, monkeypatch):
    monkeypatch.setattr(
        energies.field, "CORNER_TABLE_AFTER", 0 if lookup == "corner_table" else 10**9
    )
    from test_fused import random_cloud

    robot = Panda()
    field = VoxelDistanceField.from_points(
        random_cloud(4).float(), (-0.1, -0.6, -0.05), (1.0, 0.6, 0.9), 0.03
    )
    guidance = Guidance(
        [
            Term("collision", 0.02, CollisionEnergy(field, barrier=0.15)),
            Term("attractor", 5.0, AttractorEnergy((0.55, 0.1, 0.2), sigma=0.1)),
        ]
    )
    decode = JointPositionDecoder(
        robot, Unnormalizer("mean_std", [*READY_Q, 0.02], [0.3] * 7 + [0.01])
    )
    host, reference = both_paths(decode, guidance, torch.float32)
    compare(host, reference, random_actions(3, batch=8, horizon=16).float(), 1e-5)


def test_a_batch_above_the_numpy_limit_takes_the_torch_path_unless_the_loops_are_in_c(
    loops, monkeypatch
):
    robot = Panda(dtype=F64)
    host, reference = both_paths(decoder(robot), term_kinds(robot, 0)["all_together"], F64)
    actions = random_actions(0, batch=HOST_MAX_CONFIGURATIONS // 6 + 1)
    assert host.host is not None
    if loops == "c_loops":
        calls = []
        decode = host.host.decode
        monkeypatch.setattr(host.host, "decode", lambda a: calls.append(1) or decode(a))
        compare(host, reference, actions, 1e-12)
        assert len(calls) == 3  # gradient, term_gradients and value: all on the host
        return

    def refuse(*args, **kwargs):
        raise AssertionError("the NumPy path ran above HOST_MAX_CONFIGURATIONS")

    monkeypatch.setattr(host.host, "decode", refuse)
    compare(host, reference, actions, 0.0)


def test_the_c_loops_run_when_built(loops):
    robot = Panda(dtype=F64)
    host, _ = both_paths(decoder(robot), term_kinds(robot, 0)["all_together"], F64)
    assert host.host is not None
    native = isinstance(host.host.kinematics, fused_native.NativeKinematics)
    collisions = [h for h in host.host.handlers if hasattr(h, "native")]
    assert collisions
    assert native == (loops == "c_loops")
    assert all((h.native is not None) == (loops == "c_loops") for h in collisions)


def test_a_nan_or_infinite_action_gives_the_same_values_on_every_path(loops):
    """A NaN or infinite action (a diverged policy) makes its chunk's energies NaN alike on the
    C, NumPy and torch paths; the other chunks keep their values; nothing raises or reads
    outside a grid."""
    robot = Panda(dtype=F64)
    host, reference = both_paths(decoder(robot), term_kinds(robot, 0)["all_together"], F64)
    actions = random_actions(0)
    actions[0, 3, 2] = float("nan")
    actions[1, 5, 0] = 1e30
    actions[3, 2, 4] = float("inf")
    weights = {t.name: t.weight for t in host.guidance.terms}
    a, ga = host.gradient(actions, weights)
    b, gb = reference.gradient(actions, weights)
    assert torch.isnan(a.value.total).tolist() == torch.isnan(b.value.total).tolist()
    assert torch.isnan(a.value.total).any() and not torch.isnan(a.value.total).all()
    torch.testing.assert_close(a.value.total, b.value.total, equal_nan=True)
    torch.testing.assert_close(ga, gb, equal_nan=True)


def test_asking_for_the_c_loops_where_they_are_not_built_says_so(monkeypatch):
    monkeypatch.setattr(fused_native, "_LIBRARY", None)
    robot = Panda(dtype=F64)
    with pytest.raises(RuntimeError, match="C loops are not built"):
        fuse(decoder(robot), term_kinds(robot, 0)["collision"], F64, "cpu", native=True)


@pytest.mark.parametrize("repellers", [fused_native.MAX_FIELDS - 1, fused_native.MAX_FIELDS + 4])
def test_a_union_of_many_repellers_gives_the_torch_path_s_numbers(loops, repellers):
    """The C loops hold up to MAX_FIELDS fields in one collision term; a larger union (a user's
    many repellers) runs that term's NumPy loops, with the same numbers either way."""
    from pathlib import Path

    from test_fused import voxel_field

    from energies import SphereRepeller, UnionField

    source = (Path(fused_native.__file__).parent / "fused_kernel.c").read_text()
    assert f"#define MAX_FIELDS {fused_native.MAX_FIELDS}\n" in source
    robot = Panda(dtype=F64)
    g = torch.Generator().manual_seed(repellers)
    centres = torch.rand(repellers, 3, generator=g, dtype=F64) * 0.6 + torch.tensor([0.2, -0.3, 0])
    parts = (voxel_field(0), *(SphereRepeller(tuple(c.tolist()), 0.05) for c in centres))
    guidance = Guidance([Term("collision", 0.03, CollisionEnergy(UnionField(parts), 0.15))])
    host, reference = both_paths(decoder(robot), guidance, F64)
    assert host.host is not None
    in_c = host.host.handlers[0].native is not None
    assert in_c == (loops == "c_loops" and repellers + 1 <= fused_native.MAX_FIELDS)
    compare(host, reference, random_actions(5), 1e-12)


def test_the_c_loops_give_the_same_bits_on_one_thread_and_on_two(loops):
    """Built with OpenMP, the loops split configurations and points over torch's threads;
    every sum keeps its serial order, so the numbers must not change with the thread count."""
    if loops != "c_loops":
        pytest.skip("a thread count only matters to the C loops")
    robot = Panda(dtype=F64)
    host, reference = both_paths(decoder(robot), term_kinds(robot, 1)["all_together"], F64)
    actions = random_actions(5, batch=16, horizon=16)  # 16·16·61 points: above PARALLEL_WORK
    weights = {t.name: t.weight for t in host.guidance.terms}
    before = torch.get_num_threads()
    results = {}
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            assert fused_native.parallel_threads() in (1, threads)  # 1: built without OpenMP
            value, grad = host.gradient(actions, weights)
            results[threads] = (value.value.total.clone(), grad.clone(), host.value(actions).total)
    finally:
        torch.set_num_threads(before)
    for one, two in zip(results[1], results[2], strict=True):
        assert torch.equal(one, two)
    _, expected = reference.gradient(actions, weights)  # and they are still the right numbers
    same(results[2][1], expected, 1e-12)


def test_fusing_again_reuses_the_robot_and_field_tables_and_a_new_field_gets_its_own():
    """A re-plan fuses anew: the host tables of the same robot and field are made once, a
    different field's grids are its own (each still equals the torch path), and a field's
    grids go with it."""
    from test_fused import voxel_field

    import energies.fused_numpy as fused_numpy

    robot = Panda(dtype=F64)
    decode = decoder(robot)
    fields = [voxel_field(0), voxel_field(1)]
    guidances = [
        Guidance([Term("collision", 0.03, CollisionEnergy(f, barrier=0.15))]) for f in fields
    ]
    hosts = []
    for guidance in guidances:
        host, reference = both_paths(decode, guidance, F64)
        compare(host, reference, random_actions(0), 1e-12)
        hosts.append(host.host)
    again = fuse(decode, guidances[0], F64, "cpu")
    assert again is not None and again.host is not None
    assert again.host.kinematics is hosts[0].kinematics is hosts[1].kinematics
    assert again.host.handlers[0].voxels[0] is hosts[0].handlers[0].voxels[0]
    assert hosts[1].handlers[0].voxels[0] is not hosts[0].handlers[0].voxels[0]
    cached = len(fused_numpy._VOXELS)
    del again, hosts, host, reference, guidances, guidance, fields
    gc.collect()
    assert len(fused_numpy._VOXELS) == cached - 2
