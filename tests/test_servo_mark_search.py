"""The mark searched for anywhere in the frames, without the encoders
(safetyd.servo.mark_search), and what it adds to the pose cross-check: a
gross encoder error, which moves the mark's image out of the window the
check searches, is a mismatch instead of no estimate at all; people dressed
in the mark's colours are not taken for the mark."""

import math

import numpy as np
import pytest

from safetyd.config import load_zones
from safetyd.pose_check import JointHistory, PoseCheck
from safetyd.servo.mark_search import MarkSearch
from safetyd.servo.pose_estimate import pose_disagreement
from safetyd.types import Frame

sim_world = pytest.importorskip("sim.world")
from sim.spec import HumanSpec, WorldSpec  # noqa: E402

ZONES = load_zones("zones/lab.yaml")
# pure mark colours as clothing (RGB): green, magenta, cyan, yellow, blue
MARK_RGB = [(0, 255, 0), (255, 0, 255), (0, 255, 255), (255, 255, 0), (0, 0, 255)]
POSES = [(-134, 20, 8, 32, -28, 85, -77), (-106, 22, -1, 55, 7, 36, 54), (132, 5, -3, 49, -33, 83, -13),
         (179, 18, 15, 34, -37, 79, 16), (-69, 13, -33, 42, -38, 79, -6), (22, 39, 33, 79, -35, 76, 33),
         (0, 30, 0, 60, 0, 60, 0), (90, 25, 10, 70, 20, 50, -30)]


def dressed_people(n=5, radius=1.3):
    """n people in the mark's colours standing around the arm."""
    return tuple(HumanSpec(id=f"p{i}", rgb=MARK_RGB[i % 5],
                           path=((0.0, radius * math.cos(2 * math.pi * i / n + 0.3),
                                  radius * math.sin(2 * math.pi * i / n + 0.3)),))
                 for i in range(n))


def render(qd, humans=(), masks=False):
    w = sim_world.World(WorldSpec(zones=ZONES, arm_task=[(0.0, tuple(qd))], sensor_noise_sigma=2.0,
                                  face_px=192, supersample=2, humans=humans))
    w.step_to(0.05)
    q = np.array(w.joint_state().positions, float)
    cams = list(w.cameras.values())
    imgs = [w.render(c.name) for c in cams]
    people = [w.person_masks()[c.name] for c in cams] if masks else None
    model = w.model
    w.close()
    return (model, cams, imgs, q, people) if masks else (model, cams, imgs, q)


def paint_out_mark(model, cams, imgs, q, grey=(128, 128, 128)):
    """The frames with the mark's spheres painted over in the ceiling's grey."""
    out = []
    for cam, im in zip(cams, imgs):
        im = im.copy()
        px, inside = cam.project_base(np.stack(list(model.mark_points(q).values())))
        rows, cols = np.mgrid[0:im.shape[0], 0:im.shape[1]]
        for (cx, cy), ok in zip(px, inside):
            if ok:
                im[(cols - cx) ** 2 + (rows - cy) ** 2 <= 18 ** 2] = grey
        out.append(im)
    return out


def confetti(img, mask, rng, r_px, spacing):
    """Clothing printed with discs of the five mark colours (radius ~r_px, ~spacing apart) on the
    person pixels of mask: small round blobs of every colour, as the mark's spheres are."""
    import cv2
    bgr = [(0, 255, 0), (255, 0, 255), (255, 255, 0), (0, 255, 255), (255, 0, 0)]
    layer = img.copy()
    H, W = mask.shape
    for y in np.arange(0, H, spacing):
        for x in np.arange(0, W, spacing):
            cx, cy = x + rng.uniform(-0.3, 0.3) * spacing, y + rng.uniform(-0.3, 0.3) * spacing
            if 0 <= int(cy) < H and 0 <= int(cx) < W and mask[int(cy), int(cx)]:
                cv2.circle(layer, (int(round(cx * 16)), int(round(cy * 16))),
                           int(round(r_px * rng.uniform(0.8, 1.2) * 16)), bgr[rng.integers(5)], -1,
                           lineType=cv2.LINE_AA, shift=4)
    out = img.copy()
    out[mask] = layer[mask]
    return out


@pytest.fixture(scope="module")
def scenes():
    return [render(qd, dressed_people()) for qd in POSES]


def check(model, cams, imgs, q_enc, **kw):
    """PoseCheck.error_m (confirm=1) on these frames with the encoders reading q_enc."""
    pc = PoseCheck(cams, model, confirm=1, **kw)
    h = JointHistory()
    h.add(0.0, q_enc)
    return pc.error_m([Frame(camera=c.name, seq=0, stamp=0.0, image=im) for c, im in zip(cams, imgs)], h), pc


def test_the_search_finds_the_tool_among_people_dressed_in_the_mark_colours(scenes):
    """No encoders: the tool within 3 cm on at least 6 of the 8 poses, and never a wrong pose
    (whole spheres only: a partly hidden one pulls the estimate by up to ~2 cm)."""
    ms = MarkSearch()
    errs = []
    for model, cams, imgs, q in scenes:
        got = ms.estimate(cams, imgs)
        if got is not None:
            errs.append(pose_disagreement(got[0], model.tool_pose(q))[0])
    assert len(errs) >= 6, errs
    assert max(errs) < 0.03, errs


@pytest.mark.parametrize("offset_deg", [40, 90, 180])
def test_a_gross_joint_1_error_is_a_mismatch_not_a_missing_estimate(scenes, offset_deg):
    """Joint 1's encoder off by 40, 90, 180 degrees: where the window search finds nothing (None
    without the search anywhere: what the check did before), the search reports the true
    disagreement."""
    blind, found = 0, 0
    for model, cams, imgs, q in scenes:
        q_enc = q.copy()
        q_enc[0] += math.radians(offset_deg)
        truth = pose_disagreement(model.tool_pose(q), model.tool_pose(q_enc))[0]
        assert truth > 0.3
        window_only, _ = check(model, cams, imgs, q_enc, search_anywhere=False)
        err, pc = check(model, cams, imgs, q_enc)
        if window_only is not None:          # the window still caught the mark: the search is not asked
            assert err == window_only and not pc.last_searched
            continue
        blind += 1
        if err is not None:
            found += 1
            assert pc.last_searched
            assert abs(err - truth) < 0.03, (err, truth)
    assert blind >= (4 if offset_deg == 40 else 8)
    assert found >= blind - 2


def test_with_the_mark_painted_out_people_in_its_colours_give_no_estimate(scenes):
    """The mark's spheres painted over with the grey of the ceiling: the five people in the mark's
    colours are the only candidates, and no pose is made of them, with right or wrong encoders."""
    ms = MarkSearch()
    for model, cams, imgs, q in scenes:
        painted = paint_out_mark(model, cams, imgs, q)
        # the clothing is there to be found: four or more of the colours in some camera
        assert max(len(ms.detector.candidates(im, cam.circle_mask())) for cam, im in zip(cams, painted)) >= 4
        assert ms.hypothesis(cams, painted) is None
        q_enc = q.copy()
        q_enc[0] += math.radians(90)
        assert check(model, cams, painted, q_enc)[0] is None


def test_confetti_clothing_in_the_marks_colours_never_makes_a_gross_mismatch_and_bounds_the_search():
    """A review's finding: four people in clothing printed with discs of the five mark colours, the mark
    hidden, the encoders right.  One camera's discs can line up with a rigid mark within 2.5 px (the
    first search took 4 of 436 such checks for a 0.5-1.7 m error: a latched FAULT), and with every
    combination tried a check cost up to 340 ms (beyond the 0.1 s cycle limit: a cycle_overrun FAULT).
    Now a gross disagreement needs two views, and the combinations that could be one mark are bounded:
    no gross report, at most 30 PnP fits per camera."""
    rng = np.random.default_rng(7)
    fits = []
    orig = MarkSearch._pnp
    MarkSearch._pnp = staticmethod(lambda *a: (fits.append(1), orig(*a))[1])
    try:
        reports, checks = [], 0
        for qd in POSES[:4]:
            people = tuple(HumanSpec(id=f"p{i}", rgb=(200, 200, 200), path=((0.0, r * math.cos(a), r * math.sin(a)),))
                           for i, (r, a) in enumerate(zip(rng.uniform(0.7, 1.6, 4), rng.uniform(0, 2 * math.pi, 4))))
            model, cams, imgs, q, masks = render(qd, people, masks=True)
            hidden = paint_out_mark(model, cams, imgs, q)
            for _ in range(4):
                r_px = rng.uniform(3, 8)
                frames = [confetti(im, m, rng, r_px, r_px * rng.uniform(2.5, 5.0)) for im, m in zip(hidden, masks)]
                ms = MarkSearch()
                cands = ms.candidates(cams, frames)
                assert max(len(c) for c in cands) == 5 and max(len(b) for c in cands for b in c.values()) == 5
                fits.clear()
                ms.hypothesis(cams, frames, cands)
                assert len(fits) <= 2 * ms.settings.max_hypotheses
                err, _ = check(model, cams, frames, q)
                checks += 1
                if err is not None:
                    reports.append(err)
    finally:
        MarkSearch._pnp = staticmethod(orig)
    assert checks == 16 and all(e < 0.15 for e in reports), reports


def test_a_degenerate_estimate_is_no_estimate_not_an_error():
    """Observations that leave the estimator's normal equations singular (here: every weight 0) gave a
    LinAlgError, which the daemon turns into FAULT internal_error; now the estimate is not ok."""
    from safetyd.camera import FisheyeCamera
    from safetyd.servo.pose_estimate import default_points_tool, estimate_tool_pose
    cams = [FisheyeCamera.from_config(c) for c in ZONES.cameras]
    pts = default_points_tool()
    X = np.eye(4)
    X[:3, 3] = [0.5, 0.0, 1.0]
    _, _, ok = estimate_tool_pose(cams, [{n: np.array([300.0, 200.0]) for n in pts}, {}], X,
                                  weights=[{n: 0.0 for n in pts}, {}])
    assert ok is False



def test_one_joint_miss_is_zero_for_a_tool_one_wrong_joint_explains_and_large_for_clutter():
    """A gross error seen by one camera only counts where one wrong joint angle would put the tool:
    each joint alone moves it on a circle about its axis.  The confetti false hypotheses of the
    review were 0.07-0.32 m from every such circle; the threshold is 0.03 m."""
    from safetyd.arm_model import ArmModel
    from safetyd.pose_check import one_joint_miss_m
    arm = ArmModel.load("pa10")
    rng = np.random.default_rng(3)
    two = []
    for _ in range(20):
        q = np.radians(rng.uniform(-60, 60, 7))
        for j in range(7):
            q2 = q.copy()
            q2[j] += rng.uniform(-3, 3)
            assert one_joint_miss_m(arm, q, arm.tool_pose(q2)[:3, 3]) < 1e-9
        q3 = q.copy()
        q3[[0, 3]] += np.radians(40)                                          # two joints off
        two.append(one_joint_miss_m(arm, q, arm.tool_pose(q3)[:3, 3]))
    # two joints wrong by 40 degrees is not one joint wrong: mostly far from every circle
    assert np.median(two) > 0.05 and np.mean(np.array(two) > 0.03) >= 0.7, np.round(two, 3)
    misses = [one_joint_miss_m(arm, np.radians(rng.uniform(-60, 60, 7)), rng.uniform(-1, 1, 3) + [0, 0, 1])
              for _ in range(200)]
    assert np.median(misses) > 0.1 and np.mean(np.array(misses) < 0.03) < 0.1


@pytest.mark.parametrize("search_err, views", [(0.02, 1), (0.02, 2), (0.06, 2)])
def test_an_agreement_of_the_search_never_hides_what_the_window_measures(monkeypatch, search_err, views):
    """A review's construction: the encoders 6.5 cm off (above the 5 cm limit), the window's estimate
    failing every other check, the search's tool 0.5-4.5 cm from the encoders' (its own error is 2-3
    cm).  The check reports the smallest of its last three, so a search agreement that entered that
    record reported 4.5 cm for ever: no mismatch, no pose_unverified.  Now it refreshes, never lowers."""
    import types

    import safetyd.pose_check as pcm
    from safetyd.arm_model import ArmModel
    arm = ArmModel.load("pa10")
    q = np.array([0.3, 0.5, 0.0, 1.0, 0.0, 0.6, 0.0])
    X_enc = arm.tool_pose(q)

    def shifted(d):
        X = X_enc.copy()
        X[0, 3] += d
        return X
    window_ok = iter([True, False] * 20)
    monkeypatch.setattr("safetyd.servo.mark.observe_weighted", lambda *a, **k: ({}, {}))
    monkeypatch.setattr("safetyd.servo.pose_estimate.estimate_tool_pose",
                        lambda cams, obs, X0, weights=None, **k: (shifted(0.065), 0.5, next(window_ok)))
    cams = [types.SimpleNamespace(name="c0"), types.SimpleNamespace(name="c1")]
    pc = pcm.PoseCheck(cams, arm, agree_m=0.05)
    pc.search = types.SimpleNamespace(estimate=lambda c, i: (shifted(0.065 - search_err), 0.8, views))
    h = JointHistory()
    img = np.zeros((4, 4, 3), np.uint8)
    reports = []
    for k in range(12):
        h.add(0.2 * k, q)
        reports.append(pc.error_m([Frame(camera=c.name, seq=k, stamp=0.2 * k, image=img) for c in cams], h))
    got = [r for r in reports if r is not None]
    assert got and all(r >= 0.065 - 1e-9 for r in got[-3:]), reports      # the mismatch stands, and latches


def test_a_frame_of_another_size_is_searched_without_the_lens_mask_not_an_error(scenes):
    """The lens mask is the configured image's; a frame of another size (a misconfigured camera) made
    the boolean mask index fail, which the daemon turns into FAULT internal_error from the pose check."""
    model, cams, imgs, q = scenes[0]
    small = [np.ascontiguousarray(im[::2, ::2]) for im in imgs]
    ms = MarkSearch()
    ms.estimate(cams, small)                      # raised IndexError before
    cands = ms.candidates(cams, small)
    assert sum(len(c) for c in cands) >= 4        # the mark's colours are still found, at half scale
