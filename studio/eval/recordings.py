"""The drawer experiment's human wrist paths, made with a kinematic mismatch.

We have no person here, so the "human" is the scripted drawer motion replayed as a hand would do
it: the wrist sits a few centimetres off the Panda's grasp point (a hand is not a gripper) and
moves at another speed than the robot's demonstrations. The path is recorded beside the cabinet
(its anchor), so it follows the cabinet's randomised placement. `omniguide eval --make-recordings`
writes these files into recordings/.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from studio.sim.expert import drawer_waypoints, min_jerk
from studio.sim.scene import load_named
from studio.sim.world import World
from studio.wrist.path import WristPath

WRIST_OFFSET = np.array([-0.02, 0.03, 0.025])  # metres from the grasp point to the wrist
SPEED = 1.25  # the hand moves this many times faster than the scripted robot
RATE_HZ = 30.0  # a hand tracker's sample rate


def human_drawer_path(drawer: str) -> WristPath:
    scene = load_named("drawer")  # the unrandomised placement
    with World(scene) as world:
        position, quat = world.ee_pose()
        rotation = Rotation.from_quat([quat[1], quat[2], quat[3], quat[0]])
        anchor = world.object_position(scene.task.target)
        waypoints = drawer_waypoints(world, drawer)
    points, turns, times, clock = [position], [rotation], [0.0], 0.0
    for wp in waypoints:
        seconds = wp.seconds / SPEED
        count = max(1, round(seconds * RATE_HZ))
        s = min_jerk(np.arange(1, count + 1) / count)
        slerp = Slerp([0.0, 1.0], Rotation.concatenate([rotation, wp.rotation]))
        for k in range(count):
            points.append(position + s[k] * (wp.position - position))
            turns.append(slerp([s[k]])[0])
            times.append(clock + (k + 1) * seconds / count)
        position, rotation, clock = wp.position, wp.rotation, clock + seconds
    xyzw = Rotation.concatenate(turns).as_quat()
    return WristPath(
        positions=np.array(points) + WRIST_OFFSET,
        timestamps=np.array(times),
        orientations=xyzw[:, [3, 0, 1, 2]],
        scene="drawer",
        anchor=scene.task.target,
        anchor_position=(float(anchor[0]), float(anchor[1]), float(anchor[2])),
    )


def recording_name(drawer: str) -> str:
    return f"drawer_{drawer}.json"
