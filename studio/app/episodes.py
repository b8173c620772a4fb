"""A rollout's report: one status line for an episode (and, for a mode-conditioned policy, the
mode of each re-plan and where it switched), and the robot's clearance to what counts for safety;
with ROLLOUT_CHUNKS, enough re-plans for the longest episode eval runs."""

from __future__ import annotations

import math

import pybullet as pb

from studio.app.lookahead_view import mode_label
from studio.control.rollout import EPISODE_SECONDS, EXECUTE, EpisodeResult
from studio.sim.world import CONTROL_HZ, World

# Enough re-plans of EXECUTE actions for the longest episode eval runs.
ROLLOUT_CHUNKS = math.ceil(max(EPISODE_SECONDS.values()) * CONTROL_HZ / EXECUTE)
CLEARANCE_RANGE = 0.5  # metres: farther than this from every static body counts as this


def robot_clearance(world: World) -> float:
    """The robot's smallest distance (m) to static geometry, the bodies that count for safety
    (the base on its table and the drawers, which are for touching, left out as in contacts)."""
    smallest = CLEARANCE_RANGE
    for name, body in world.static.items():
        articulated = name in world.articulated
        for point in pb.getClosestPoints(
            world.robot, body, CLEARANCE_RANGE, physicsClientId=world.client
        ):
            if point[3] == -1 or (articulated and point[4] >= 0):
                continue
            smallest = min(smallest, float(point[8]))
    return smallest


def centimetres(metres: float) -> str:
    """`metres` in cm to 0.1, never "-0.0" (a contact's depth that rounds to nothing is 0.0)."""
    return f"{round(metres * 100, 1) + 0.0:.1f}"  # -0.0 + 0.0 is 0.0


def episode_report(result: EpisodeResult, clearance: float) -> str:
    """One status line: success, safety, what was achieved, the clearance and the contacts."""
    bodies = sorted({c["body"] for c in result.contacts})
    safety = "safe" if result.safe else "contact with " + ", ".join(bodies)
    achieved = result.achieved or "nothing"
    far = clearance >= CLEARANCE_RANGE
    clearance_text = f"≥ {CLEARANCE_RANGE:g} m" if far else f"{centimetres(clearance)} cm"
    text = (
        f"success: {'yes' if result.success else 'no'}; safety: {safety}; "
        f"achieved: {achieved} (intended {result.intended}); "
        f"smallest clearance: {clearance_text}; {result.steps} steps, {result.replans} re-plans "
        "from the scene's start"
    )
    if result.contacts:
        text += "; contacts: " + ", ".join(
            f"{c['robot_link']}–{c['body']} at step {c['step']}" for c in result.contacts
        )
    if result.modes:
        text += "\n\n" + mode_report(result)
    return text


def mode_report(result: EpisodeResult) -> str:
    """The mode each re-plan sampled in, by the control step it planned at, and the re-plans
    where it changed (EpisodeResult.modes, .switches)."""

    def label(mode: list[int]) -> str:
        return mode_label((mode[0], mode[1]))

    planned = "; ".join(f"{m['step']} → {label(m['mode'])}" for m in result.modes)
    switches = result.switches
    switched = (
        "none"
        if not switches
        else "; ".join(
            f"at step {s['step']}, {label(s['from'])} → {label(s['to'])}" for s in switches
        )
    )
    return f"Mode per re-plan (step → mode): {planned}\n\nMode switches: {switched}"
