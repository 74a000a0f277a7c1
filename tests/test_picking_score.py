"""The benchmark's judge of ``pick --grasps``: known grasps on a known plate.

A 100 x 60 x 2 mm plate with a 3 mm hole lies flat with its top at z = 2; a 20 mm round
pad grasps it straight down.  Each grasp below is built to pass or to fail exactly one
criterion of :func:`o3dgrasp.testing.picking_score.free_grasps_hold`.
"""

from __future__ import annotations

import tomllib
from types import SimpleNamespace

import numpy as np
from scipy.spatial.transform import Rotation

from o3dgrasp.gripper.files import gripper_from_dict
from o3dgrasp.testing import meshes
from o3dgrasp.testing.locating_score import match_instances
from o3dgrasp.testing.picking_score import free_grasps_hold

PAD = """
name = "pad"
kind = "vacuum"
[[pads]]
shape = "circle"
diameter = 20.0
"""


def _plate():
    outer = meshes.rectangle((50.0, 30.0), (100.0, 60.0))
    hole = meshes.circle((75.0, 30.0), 3.0)  # 5 mm right of a grasp at (70, 30)
    m = meshes.extrude_polygon(outer, [hole], thickness_mm=2.0)
    return np.asarray(m[0]), np.asarray(m[1])


def _tcp(x: float, y: float, *, z: float = 2.0, tilt_deg: float = 0.0) -> np.ndarray:
    """Approach (the TCP's z) straight down, tilted about x by *tilt_deg*."""
    pose = np.eye(4)
    down = Rotation.from_euler("x", 180.0, degrees=True)
    pose[:3, :3] = (Rotation.from_euler("x", tilt_deg, degrees=True) * down).as_matrix()
    pose[:3, 3] = (x, y, z)
    return pose


def _judge(*tcps_per_report, flat=True):
    """Each report is the plate at its true pose, with the free grasps given (world)."""
    gripper = gripper_from_dict(tomllib.loads(PAD), path="pad.toml", name="pad")
    v, t = _plate()
    picked, verdicts = [], []
    for tcps in tcps_per_report:
        n = len(tcps)
        picked.append(SimpleNamespace(grippers=(gripper,), gripper_index=np.zeros(n, np.int64),
                                      pads_on=np.ones((n, 1), bool)))  # fmt: skip
        verdicts.append(SimpleNamespace(free=np.arange(n), world_from_tcp=np.stack(tcps)))
    picks = SimpleNamespace(scene=SimpleNamespace(instances=tuple(picked)), instances=tuple(verdicts))
    truth = [("plate", np.eye(4), 1.0)]
    reported = [("plate", np.eye(4))] * len(tcps_per_report)
    score = match_instances(reported, truth, {"plate": (v, t)})
    return free_grasps_hold(picks, score, truth, {"plate": (v, t)}, flat={"plate": flat})


def test_a_grasp_in_the_middle_holds_and_each_fault_is_its_own_count():
    h = _judge([
        _tcp(30.0, 30.0),  # holds
        _tcp(95.0, 30.0),  # half the pad off the plate's end: misses the part
        _tcp(30.0, 30.0, z=4.0),  # 2 mm above the face: misses the TCP plane
        _tcp(30.0, 30.0, tilt_deg=6.0),  # ring within 1 mm, approach 6 degrees off
        _tcp(70.0, 30.0),  # centre and ring on material, the hole between them
    ])  # fmt: skip
    assert (h.free, h.holds, h.missed_part, h.off_normal, h.off_material) == (5, 1, 2, 1, 1)
    assert h.share == 0.2


def test_a_bent_part_is_judged_on_its_pads_reaching_it_only():
    h = _judge([_tcp(30.0, 30.0, tilt_deg=6.0), _tcp(70.0, 30.0)], flat=False)
    assert (h.free, h.holds) == (2, 2)


def test_a_report_that_is_no_true_instance_holds_nothing():
    # The plate reported twice: the second report matches no true instance.
    h = _judge([_tcp(30.0, 30.0)], [_tcp(30.0, 30.0), _tcp(60.0, 40.0)])
    assert (h.free, h.holds, h.missed_part) == (3, 1, 2)
