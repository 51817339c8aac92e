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


def at(x: float) -> np.ndarray:
    """A translation on the x axis far in front of the camera: a pure shift's MSSD and ADD are its length."""
    return np.array([x, 0.0, 1000.0])


INFO = {1: {"diameter": 10.0}, 2: {"diameter": 10.0}}


def test_the_errors_of_one_estimate():
    pe = PoseErrors({1: BOX, 2: BOX}, {1: {"diameter": 2 * math.sqrt(14)}, 2: {"diameter": 10.0}})
    assert pe.errors(1, np.eye(3), T, K, 640, np.eye(3), T) == (0.0, 0.0, 0.0)
    off = pe.errors(1, np.eye(3), T, K, 1280, np.eye(3), T + np.array([3.0, 4.0, 0.0]))
    assert off[0] == pytest.approx(5.0 / (2 * math.sqrt(14))) and off[2] == pytest.approx(off[0])
    # MSPD in a 1280-wide image counts half in BOP's 640-px units.
    assert off[1] == pytest.approx(mspd(np.eye(3), T + [3.0, 4.0, 0.0], np.eye(3), T, K, BOX, NO_SYM) / 2)
    # bop_toolkit's shortcut: translations a diameter apart make MSSD and ADD infinite, not MSPD.
    far = pe.errors(2, np.eye(3), T, K, 640, np.eye(3), T + np.array([10.0, 0.0, 0.0]))
    assert far[0] == far[2] == np.inf and np.isfinite(far[1])


def test_a_misrecognised_crop_that_outscores_the_true_one_takes_its_place():
    """The GT-box path: one crop per target, each row naming the object recognised. The crop of
    object 2 is taken for object 1 with a better score than object 1's own (exact) crop: object 1
    keeps one estimate (its inst_count), the misrecognised one, 1.2 mm = 0.12 d off; object 2 has
    none. Worked out by hand: MSSD 0.12 passes 8 of the 10 thresholds (0.15 .. 0.5), ADD 0.12 fails
    0.1; object 2 fails all. The CSV is written and read back as bop_toolkit reads it."""
    from tripose.data.bop import bop_results_csv

    gts = [(1, np.eye(3), at(0.0), 0.9), (2, np.eye(3), at(300.0), 0.8)]
    rows = [{"scene_id": 1, "im_id": 3, "obj_id": 1, "score": 0.5, "R": np.eye(3), "t_mm": at(0.0)},       # object 1's crop
            {"scene_id": 1, "im_id": 3, "obj_id": 1, "score": 0.9, "R": np.eye(3), "t_mm": at(1.2)}]       # object 2's crop
    estimates = []
    for line in bop_results_csv(rows).splitlines()[1:]:
        _, _, obj, score, R, t, _ = line.split(",")
        estimates.append((int(obj), np.array(R.split(), float).reshape(3, 3), np.array(t.split(), float), float(score)))
    pe = PoseErrors({1: BOX, 2: BOX}, INFO)
    pe.add_frame((1, 3), gts, {1: 1, 2: 1}, estimates, K, 640)
    s = pe.scores(n_boot=200)
    assert s["test/bop/n"] == 2 and s["test/bop/frames"] == 1
    assert s["test/bop/ar_mssd"] == pytest.approx((0.8 + 0.0) / 2)
    assert s["test/bop/add_s_0.1d"] == 0.0
    # Scored crop by crop (each target against its own crop), object 1 would be right everywhere:
    # AR_MSSD 0.5, ADD(-S) 0.5, above what bop_toolkit gives for this CSV.
    alone = PoseErrors({1: BOX, 2: BOX}, INFO)
    alone.add_frame((1, 3), gts, {1: 1, 2: 1}, estimates[:1], K, 640)
    assert alone.scores(n_boot=200)["test/bop/ar_mssd"] == pytest.approx(0.5)


def test_many_instances_are_matched_per_threshold_among_the_most_visible():
    """Three instances of object 1, two of them targets (inst_count 2): the most visible two, at
    x = 0 (visib 0.9) and x = 3.5 mm (0.6); the one at x = -0.3 (0.2) is not. Estimates: A (score
    0.9) at x = 0.8, B (0.8) at x = -0.3, C (0.1) exactly on the second target, cut by inst_count.
    By hand, MSSD over d = 10 mm: A is 0.08 from target 1 and 0.27 from target 2, B 0.03 and 0.38.
    At 0.05 A matches nothing and B takes target 1; from 0.1 A takes target 1 and B gets target 2
    only from 0.4: target 1 is found at 10 thresholds, target 2 at 3, AR = 0.65 (one matching by
    the smallest MSSD would give target 1 to A everywhere: 0.6). ADD at 0.1: target 1 only, 0.5."""
    gts = [(1, np.eye(3), at(0.0), 0.9), (1, np.eye(3), at(-0.3), 0.2), (1, np.eye(3), at(3.5), 0.6)]
    est = [(1, np.eye(3), at(0.8), 0.9), (1, np.eye(3), at(-0.3), 0.8), (1, np.eye(3), at(3.5), 0.1)]
    pe = PoseErrors({1: BOX}, {1: INFO[1]})
    pe.add_frame((1, 0), gts, {1: 2}, est, K, 640)
    s = pe.scores(n_boot=200)
    assert s["test/bop/n"] == 2
    assert s["test/bop/ar_mssd"] == pytest.approx(0.65)
    assert s["test/bop/add_s_0.1d"] == pytest.approx(0.5)
    # The order of equal scores is the file's; more estimates than inst_count do not count.
    pe2 = PoseErrors({1: BOX}, {1: INFO[1]})
    pe2.add_frame((1, 0), gts, {1: 2}, [est[2], *est[:2]], K, 640)
    assert pe2.scores(n_boot=200)["test/bop/ar_mssd"] == pytest.approx(0.65)


def test_no_estimate_and_other_objects_estimates():
    pe = PoseErrors({1: BOX, 2: BOX}, INFO)
    gts = [(1, np.eye(3), at(0.0), 1.0), (2, np.eye(3), at(300.0), 1.0)]
    # Object 2 is not a target of this frame: its exact estimate is ignored, not a false positive.
    pe.add_frame((1, 0), gts, {1: 1}, [(2, np.eye(3), at(300.0), 1.0)], K, 640)
    pe.add_frame((1, 1), gts, {1: 1, 2: 1}, [(1, np.eye(3), at(0.0), 0.3), (2, np.eye(3), at(300.0), 0.3)], K, 640)
    s = pe.scores(n_boot=500)
    assert s["test/bop/n"] == 3 and s["test/bop/frames"] == 2
    assert s["test/bop/ar_mssd"] == pytest.approx(2 / 3)
    assert s["test/bop/ar_mssd_mspd"] == pytest.approx((s["test/bop/ar_mssd"] + s["test/bop/ar_mspd"]) / 2)
    # Frames are resampled whole: the interval's ends are means of whole frames' targets.
    lo, hi = s["test/bop/ar_mssd_ci95"]
    assert lo == pytest.approx(0.0) and hi == pytest.approx(1.0)
    one = pe.scores("report/bop", frames=[(1, 1)], n_boot=200)
    assert one["report/bop/n"] == 2 and one["report/bop/ar_mssd"] == 1.0 and one["report/bop/ar_mssd_ci95"] == [1.0, 1.0]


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
