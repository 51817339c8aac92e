"""BOP pose errors against cases computed by hand."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tripose.metrics.bop_errors import (
    MSPD_TAUS_PX,
    MSSD_TAUS,
    PoseErrors,
    add,
    adi,
    average_recall,
    mspd,
    mssd,
    symmetry_transforms,
)


def rot_z(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])


# The 8 corners of a 2 x 4 x 6 box centred on the origin.
BOX = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-2.0, 2.0) for z in (-3.0, 3.0)])
NO_SYM = symmetry_transforms({})
T = np.array([0.0, 0.0, 100.0])
K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])


def test_box_rotated_90_about_z():
    # A corner (x, y) goes to (-y, x): it moves by |(x + y, x - y)| = sqrt(2 (x^2 + y^2)) = sqrt(10).
    R = rot_z(90)
    assert mssd(R, T, np.eye(3), T, BOX, NO_SYM) == pytest.approx(math.sqrt(2 * (1 + 4)))
    assert add(R, T, np.eye(3), T, BOX) == pytest.approx(math.sqrt(10))
    # ADD-S: the rotated corners are (+-2, +-1, z); the nearest to (1, 2, z) is (2, 1, z), sqrt(2) away.
    assert adi(R, T, np.eye(3), T, BOX) == pytest.approx(math.sqrt(2))


def test_translation_only():
    d = np.array([3.0, 4.0, 0.0])
    assert mssd(np.eye(3), T + d, np.eye(3), T, BOX, NO_SYM) == pytest.approx(5.0)
    assert add(np.eye(3), T + d, np.eye(3), T, BOX) == pytest.approx(5.0)
    # A shift parallel to the image plane keeps each point's depth z: it moves 500 * 5 / z pixels.
    pts_z = BOX[:, 2] + 100.0
    expect = (500.0 * 5.0 / pts_z).max()
    assert mspd(np.eye(3), T + d, np.eye(3), T, K, BOX, NO_SYM) == pytest.approx(expect)


def test_discrete_symmetry_forgives_the_flip():
    flip = np.eye(4)
    flip[:3, :3] = rot_z(180)
    syms = symmetry_transforms({"symmetries_discrete": [flip.reshape(-1).tolist()]})
    assert len(syms[0]) == 2
    R = rot_z(180)
    assert mssd(R, T, np.eye(3), T, BOX, syms) == pytest.approx(0.0, abs=1e-9)
    assert mssd(R, T, np.eye(3), T, BOX, NO_SYM) == pytest.approx(2 * math.sqrt(1 + 4))


def test_continuous_symmetry_of_a_cylinder():
    # Points on a cylinder of radius 10 about z, through the offset (5, 0, 0).
    a = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    pts = np.concatenate([np.stack([5 + 10 * np.cos(a), 10 * np.sin(a), np.full_like(a, h)], 1) for h in (-20.0, 20.0)])
    info = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [5, 0, 0]}]}
    syms = symmetry_transforms(info, max_step=0.01)
    assert len(syms[0]) == math.ceil(math.pi / 0.01)
    # Any turn about the cylinder's own axis: points map onto the same surface.
    c, s = math.cos(0.7), math.sin(0.7)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    t_e = T + (np.array([5.0, 0, 0]) - R @ np.array([5.0, 0, 0]))
    # Discretisation: the nearest step is within pi/314 rad, a chord of at most 10 * pi / 314.
    assert mssd(R, t_e, np.eye(3), T, pts, syms) < 10 * math.pi / 314 + 1e-9
    # Without the symmetry the same estimate is off by the chord of 0.7 rad on radius 10.
    assert mssd(R, t_e, np.eye(3), T, pts, NO_SYM) == pytest.approx(2 * 10 * math.sin(0.35), rel=0.02)
    # A tilt of the axis is not forgiven.
    tilt = np.array([[1, 0, 0], [0, math.cos(0.3), -math.sin(0.3)], [0, math.sin(0.3), math.cos(0.3)]])
    assert mssd(tilt, T, np.eye(3), T, pts, syms) > 5.0


def test_average_recall_and_the_wrong_object():
    assert average_recall([0.0, np.inf], MSSD_TAUS) == pytest.approx(0.5)
    # 0.12 passes 0.15 .. 0.5 (8 of 10 thresholds); strictly below, as BOP: 0.05 fails 0.05.
    assert average_recall([0.12], MSSD_TAUS) == pytest.approx(0.8)
    assert average_recall([0.05], MSSD_TAUS) == pytest.approx(0.9)
    assert average_recall([12.0], MSPD_TAUS_PX) == pytest.approx(0.8)
    assert average_recall([], MSSD_TAUS) == 0.0


def test_pose_errors_collects_and_scores():
    info = {1: {"diameter": 2 * math.sqrt(14)}, 2: {"diameter": 10.0}}
    pe = PoseErrors({1: BOX, 2: BOX}, info)
    exact = pe.add(1, np.eye(3), T, K, 640, 1, np.eye(3), T)
    assert exact == (0.0, 0.0, 0.0)
    wrong = pe.add(1, np.eye(3), T, K, 640, 2, np.eye(3), T)
    assert wrong == (np.inf, np.inf, np.inf)
    off = pe.add(1, np.eye(3), T, K, 1280, 1, np.eye(3), T + np.array([3.0, 4.0, 0.0]))
    assert off[0] == pytest.approx(5.0 / info[1]["diameter"])
    # MSPD in a 1280-wide image counts half in BOP's 640-px units.
    assert off[1] == pytest.approx(mspd(np.eye(3), T + [3.0, 4.0, 0.0], np.eye(3), T, K, BOX, NO_SYM) / 2)
    scores = pe.scores()
    assert scores["test/bop/n"] == 3
    assert scores["test/bop/ar_mssd"] == pytest.approx((1.0 + 0.0 + average_recall([off[0]], MSSD_TAUS)) / 3)
    assert scores["test/bop/add_s_0.1d"] == pytest.approx(1 / 3)
    assert scores["test/bop/ar_mssd_mspd"] == pytest.approx((scores["test/bop/ar_mssd"] + scores["test/bop/ar_mspd"]) / 2)


def test_a_frames_estimates_are_matched_greedily_by_score():
    info = {1: {"diameter": 10.0}, 2: {"diameter": 10.0}}
    pe = PoseErrors({1: BOX, 2: BOX}, info)
    near, far = T + [0.2, 0, 0], T + [0.0, 0, 30.0]
    targets = [(1, np.eye(3), T), (1, np.eye(3), T + [50.0, 0, 0]), (2, np.eye(3), T)]
    # The best-scored estimate takes the nearer of object 1's targets; the second the other one;
    # object 2's target has only an estimate of object 1 left, so it is missed.
    estimates = [(1, np.eye(3), far + [50.0, 0, 0], 0.5), (1, np.eye(3), near, 0.9), (1, np.eye(3), T, 0.1)]
    pe.add_frame(targets, estimates, K, 640)
    assert pe.rows[0][0] == pytest.approx(0.02) and pe.rows[1][0] == pytest.approx(3.0)
    assert pe.rows[2] == (np.inf, np.inf, np.inf)
    pe.add_frame(targets[:1], [], K, 640)  # no detection: missed
    assert len(pe.rows) == 4 and pe.rows[3][0] == np.inf


def test_results_file_names_parse_back_as_bop_reads_them():
    from tripose.data.bop import results_filename

    def bop_parse(name: str) -> tuple[str, str, str, str | None]:  # bop_toolkit's documented rule
        info = name.split(".")[0].split("_")
        ds = info[1].split("-")
        return info[0], ds[0], ds[1], ds[2] if len(ds) > 2 else None

    assert results_filename("tripose", "lmo", "test") == "tripose_lmo-test.csv"
    assert bop_parse(results_filename("tripose", "tless", "test_primesense")) == ("tripose", "tless", "test", "primesense")
    assert bop_parse(results_filename("tri_pose", "lm-o_sub", "val")) == ("tripose", "lmosub", "val", None)
    with pytest.raises(ValueError, match="empty dataset name"):
        results_filename("tripose", "_-", "test")
