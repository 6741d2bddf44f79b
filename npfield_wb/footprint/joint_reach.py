"""How fast the robot's points can move when its joints turn: a bound for every configuration.

A point `p` of the link after joint `k` moves at `|dp/dt| <= sum_j |dq_j/dt| |p - o_j|` over
the joints `j <= k` (`o_j` a point on joint `j`'s axis). `|p - o_j|` is bounded for every
configuration by the chain of fixed distances between successive joint origins from `j` to `k`
plus `|p - o_k|`, which is rigid: that gives per joint a reach `r_j` (metres per radian). The
arm motions' continuous check (`planning.arm_motion`), the swept footprint of a moving arm
(`planning.swept_arm`), the grid provider's per-stage tables, the safety filter and the
run's clearance all bound an arm's motion with it.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from npfield_wb.footprint.robot import WholeBodyRobot


def joint_reaches(robot: WholeBodyRobot) -> tuple[np.ndarray, np.ndarray]:
    """`(6,)` metres per radian, a bound for every configuration on how fast a robot point
    moves when each joint turns; and `(P, 6)` the same for each self-collision pair's relative
    motion (module docstring)."""
    model, data = robot.model, robot.model.createData()
    q0 = pin.neutral(model)
    pin.forwardKinematics(model, data, q0)
    origins = np.array([data.oMi[j].translation for j in range(model.njoints)])
    parents = np.array(model.parents)
    # chain[j, k]: a bound on |o_k - o_j| for k after j on the chain (fixed link lengths).
    n = model.njoints
    chain = np.full((n, n), np.inf)
    for k in range(n):
        chain[k, k] = 0.0
        j, total = k, 0.0
        while j > 0:
            total += float(np.linalg.norm(origins[j] - origins[parents[j]]))
            j = parents[j]
            chain[j, k] = total
    vertices = robot.posed_vertices(q0)
    joints = [obj.parentJoint for obj in robot.collision_model.geometryObjects]
    # reach[i, j]: piece i's points are within this of joint j's origin (inf: j does not move it).
    reach = np.zeros((len(joints), n))
    for i, (k, v) in enumerate(zip(joints, vertices, strict=True)):
        own = float(np.linalg.norm(v - origins[k], axis=1).max())
        for j in range(1, n):
            if np.isfinite(chain[j, k]):
                reach[i, j] = chain[j, k] + own
    joint_reach = reach[:, 1:].max(axis=0)
    pairs = robot.collision_model.collisionPairs
    pair_reach = np.zeros((len(pairs), n - 1))
    for p, pair in enumerate(pairs):
        a, b = pair.first, pair.second
        ka, kb = joints[a], joints[b]
        if ka == kb:
            continue
        distal, near = (b, ka) if np.isfinite(chain[ka, kb]) else (a, kb)
        if not np.isfinite(chain[near, joints[distal]]):
            # Bodies on different branches: both may move, each by its own joints.
            pair_reach[p] = reach[a, 1:] + reach[b, 1:]
            continue
        # Only the joints after the nearer body's turn the distal body relative to it.
        for j in range(near + 1, joints[distal] + 1):
            if np.isfinite(chain[j, joints[distal]]):
                pair_reach[p, j - 1] = reach[distal, j]
    return joint_reach, pair_reach
