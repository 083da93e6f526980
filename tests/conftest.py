import pathlib
import sys

import numpy as np
import pytest

import snn_arm.suite  # noqa: F401 - first, so that MuJoCo loads even when MUJOCO_GL cannot

# tests/ holds helpers (the scripted planner) imported by the tests.
sys.path.insert(0, str(pathlib.Path(__file__).parent))


def forward_kinematics(q, link_length=1.0):
    """Independent planar FK: link k points at angle q1 + ... + qk (the check on MuJoCo)."""
    angles = np.cumsum(q)
    return link_length * np.array([np.cos(angles).sum(), np.sin(angles).sum()])


@pytest.fixture
def fk():
    return forward_kinematics


# The modules whose tests start processes (Ray, `snn-arm` killed and resumed) or reproduce reports,
# longest first, run before the others. pytest-xdist's worksteal gives each worker a block of the
# collection and lets an idle worker take the tail of another's queue: long tests at the front leave
# short ones to even out the end (in alphabetical order the longest came last, and the run waited
# for one of them with a core idle).
LONG_FIRST = ("test_sweep_ray.py", "test_reliability.py", "test_report.py", "test_sweep_cluster.py")


def pytest_collection_modifyitems(items):
    rank = {name: k for k, name in enumerate(LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONG_FIRST)))  # stable: each module's order kept
