"""A scripted planner for navigate that uses only the task's own actions.

It follows the BFS path of cell centres: each decision it tries the no-op, every single
joint and every pair of joints moved by +/- one step, and the combination of the single moves that helped; it
predicts each candidate's end effector with MuJoCo's kinematics (at the new joint
targets) and keeps the one nearest the next waypoint that stays clear of the walls.
"""

from __future__ import annotations

import itertools

import mujoco
import numpy as np

from snn_arm.suite import navigate


def bfs_path(grid, start):
    """Cells from ``start`` to the target, each one move nearer (distance map descent)."""
    dist = grid.distances()
    path = [start]
    while path[-1] != grid.target:
        r, c = path[-1]
        path.append(min(((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)),
                        key=lambda n: dist[n] if 0 <= n[0] < dist.shape[0] and 0 <= n[1] < dist.shape[1]
                        and dist[n] >= 0 else np.inf))
    return path


def _wall_clearance(grid, point):
    """Distance from a point to the nearest wall box (inf without walls)."""
    best = np.inf
    for _, lo, hi in grid.wall_rects():
        best = min(best, np.linalg.norm(np.maximum(0, np.maximum(lo - point, point - hi))))
    return best


def plan_episode(env, margin=0.35, lookahead=2, max_steps=1000):
    """Runs one episode with the planner; returns the list of TimeSteps."""
    task, physics = env.task, env.physics
    grid = task.grid
    n = physics.model.nu
    scratch = mujoco.MjData(physics.model.ptr)
    site = mujoco.mj_name2id(physics.model.ptr, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
    lows, highs = task.joint_limits

    def ee_at(q):
        scratch.qpos[:] = q
        mujoco.mj_kinematics(physics.model.ptr, scratch)
        return scratch.site_xpos[site, :2].copy()

    def action_for(deltas):
        bits = np.zeros((n, 2), np.int8)
        bits[deltas > 0, 0] = 1
        bits[deltas < 0, 1] = 1
        return bits.reshape(-1)

    steps = [env.reset()]
    targets = np.zeros(n)
    while not steps[-1].last() and len(steps) <= max_steps:
        path = bfs_path(grid, physics.cell(grid))
        waypoint = grid.cell_center(path[min(lookahead, len(path) - 1)])

        def score(deltas, targets=targets, waypoint=waypoint):
            q = np.clip(targets + deltas, lows, highs)
            ee = ee_at(q)
            if _wall_clearance(grid, ee) < margin:
                return np.inf
            return np.linalg.norm(ee - waypoint)

        singles = []
        for j, sign in itertools.product(range(n), (1, -1)):
            d = np.zeros(n)
            d[j] = sign * navigate.DELTA_Q
            singles.append(d)
        pairs = [a + b for a, b in itertools.combinations(singles, 2) if not (a * b).any()]
        base = score(np.zeros(n))
        helpful = [d for d in singles if score(d) < base]
        candidates = [np.zeros(n)] + singles + pairs
        if helpful:
            combined = np.zeros(n)
            for d in sorted(helpful, key=score):
                if combined[np.nonzero(d)[0][0]] == 0 and score(combined + d) < score(combined):
                    combined = combined + d
            candidates.append(combined)
        deltas = min(candidates, key=score)
        targets = np.clip(targets + deltas, lows, highs)
        steps.append(env.step(action_for(deltas)))
    return steps
