"""Localisation: blobs -> floor positions, covariance honesty, association.

The blobs come from tests/blobsim.py, which samples each person's capsule
surface through FisheyeCamera (the head's near edge is then the capsule's
top sphere, so the localiser is configured with head_radius_m = radius).
"""

import math
from pathlib import Path
from dataclasses import replace

import numpy as np
import pytest

from blobsim import Person, cameras, observe
from safetyd.config import TrackingConfig
from safetyd.localisation import LocatedDetection, Localiser

R = 0.22
CFG = TrackingConfig(person_radius_m=R, head_radius_m=R, bearing_sigma_deg=0.7, incidence_sigma_deg=0.7)


@pytest.fixture(scope="module")
def lab():
    return cameras("zones/lab.yaml")


@pytest.fixture(scope="module")
def one():
    return cameras("zones/one_camera.yaml")


@pytest.mark.parametrize("xy", [(2.0, 1.0), (0.5, 2.0), (-2.0, -3.0), (4.5, 0.2), (0.8, 0.1)])
def test_two_cameras_locate_a_noise_free_person_of_the_prior_height_exactly(lab, xy):
    dets = Localiser(lab, CFG).locate(observe(lab, [Person(xy, 1.75, R)], 3.25))
    assert len(dets) == 1
    d = dets[0]
    assert d.cameras == ("left", "right")
    assert d.stamp == 3.25
    assert np.linalg.norm(d.xy - xy) < 2e-3
    assert abs(d.height_m - 1.75) < 2e-3


@pytest.mark.parametrize("xy,h", [((0.5, 2.0), 1.6), ((2.0, 1.0), 1.9), ((-2.0, -3.0), 1.9)])
def test_two_cameras_move_the_height_toward_the_truth_and_cover_the_error(lab, xy, h):
    # the incidences of two cameras 0.7 m apart measure the height only partly:
    # the estimate lies between prior and truth, and its covariance says so
    d = Localiser(lab, CFG).locate(observe(lab, [Person(xy, h, R)], 0.0))[0]
    assert abs(d.height_m - h) < 0.6 * abs(1.75 - h)
    e = d.xy - xy
    assert float(e @ np.linalg.solve(d.cov, e)) < 4.0         # inside 2 sigma


def test_one_camera_locates_a_person_of_the_prior_height_exactly(one):
    d = Localiser(one, CFG).locate(observe(one, [Person((3.0, -1.0), 1.75, R)], 0.0))[0]
    assert d.cameras == ("front",)
    assert np.linalg.norm(d.xy - (3.0, -1.0)) < 2e-3


def _nees(cams, xy, h=None, n=400, seed=3):
    """NEES of n noisy detections; heights drawn from the prior when h is None."""
    loc = Localiser(cams, CFG)
    rng = np.random.default_rng(seed)
    e2 = []
    for _ in range(n):
        hk = rng.normal(CFG.person_height_m, CFG.height_sigma_m) if h is None else h
        d = loc.locate(observe(cams, [Person(xy, hk, R)], 0.0, rng, sigma_deg=0.7))
        assert len(d) == 1
        e = d[0].xy - xy
        e2.append(float(e @ np.linalg.solve(d[0].cov, e)))
    return np.array(e2)


@pytest.mark.parametrize("zones,xy", [("zones/lab.yaml", (2.0, 1.5)), ("zones/lab.yaml", (3.5, 0.0)),
                                      ("zones/one_camera.yaml", (2.5, 1.5))])
def test_covariance_matches_the_scatter_of_noisy_detections(zones, xy):
    # Normalised estimation error squared of a consistent 2-D estimate: mean 2,
    # 98.9 % inside 3 sigma (chi2_2 <= 9); 1000 draws, so that the fraction's own spread (0.3 %)
    # stays well inside the margin (the prior's heights reach 1.15 m at 3 sigma, where tan(incidence)
    # bends most). Heights drawn from the same prior: this checks the linearisation, not the prior's width
    e2 = _nees(cameras(zones), xy, n=1000)
    assert 1.6 < e2.mean() < 2.5
    assert np.mean(e2 <= 9.0) > 0.97


def test_height_prior_error_stays_inside_the_one_camera_covariance(one):
    # a 1.90 m person with a 1.75 +- 0.20 m prior: the error is 0.75 sigma of the prior
    e2 = _nees(one, (3.0, 1.0), 1.90, n=200)
    assert np.mean(e2 <= 9.0) > 0.95


def test_near_parallel_rays_leave_the_uncertainty_along_the_rays(lab):
    loc = Localiser(lab, CFG)
    on_axis = loc.locate(observe(lab, [Person((4.0, 0.0), 1.75, R)], 0.0))[0]
    w, V = np.linalg.eigh(on_axis.cov)
    along = abs(V[0, 1])                       # major axis's x component: the rays run along x
    assert along > 0.99
    assert math.sqrt(w[1]) > 5 * math.sqrt(w[0])
    side = loc.locate(observe(lab, [Person((0.0, 2.0), 1.75, R)], 0.0))[0]
    assert math.sqrt(np.linalg.eigvalsh(side.cov)[-1]) < 0.5 * math.sqrt(w[1])


def test_one_camera_range_uncertainty_grows_with_distance(one):
    loc = Localiser(one, CFG)
    sig = []
    for rho in (1.5, 3.0, 4.5):
        d = loc.locate(observe(one, [Person((0.35 + rho, 0.0), 1.75, R)], 0.0))[0]
        w, V = np.linalg.eigh(d.cov)
        assert abs(V[0, 1]) > 0.99                 # the long axis is the range (along x)
        sig.append(math.sqrt(w[1]))
    # the height prior's share grows like tan(alpha) ~ rho / (h - z_c)
    assert sig[0] < sig[1] < sig[2]
    assert sig[2] > 2.5 * sig[0]
    assert 0.4 < sig[2] < 1.0


def test_error_split_adds_up_to_the_covariance(lab, one):
    for cams in (lab, one):
        d = Localiser(cams, CFG).locate(observe(cams, [Person((2.0, 1.0), 1.75, R)], 0.0))[0]
        assert isinstance(d, LocatedDetection)
        total = d.R_noise + CFG.height_sigma_m**2 * np.outer(d.B, d.B)
        assert np.allclose(total[:2, :2], d.cov, atol=1e-9)
    # one camera: the height is the prior, wholly (B_h = 1); two cameras measure it (B_h << 1)
    d1 = Localiser(one, CFG).locate(observe(one, [Person((2.0, 1.0))], 0.0))[0]
    d2 = Localiser(lab, CFG).locate(observe(lab, [Person((2.0, 1.0))], 0.0))[0]
    assert abs(d1.B[2] - 1.0) < 1e-6
    assert d2.B[2] < 0.5


def test_three_people_are_associated_across_cameras_without_ghosts(lab):
    people = [Person((2.0, 1.0), 1.75, R, 1), Person((-1.0, 2.5), 1.6, R, 2), Person((1.0, -3.0), 1.9, R, 3)]
    loc = Localiser(lab, CFG)
    rng = np.random.default_rng(5)
    for _ in range(30):
        dets = loc.locate(observe(lab, people, 0.0, rng, sigma_deg=0.7))
        assert len(dets) == 3
        nearest = set()
        for p in people:
            near = min(range(3), key=lambda k: np.linalg.norm(dets[k].xy - p.xy))
            nearest.add(near)
            assert dets[near].cameras == ("left", "right")
            assert np.linalg.norm(dets[near].xy - p.xy) < 0.8
        assert len(nearest) == 3


def test_two_people_on_one_ray_of_one_camera_are_told_apart(lab):
    # both on the left camera's azimuth 0 (the x axis), 1.5 m and 3.5 m out
    people = [Person((1.15, 0.0), 1.75, R, 1), Person((3.15, 0.4), 1.75, R, 2)]
    dets = Localiser(lab, CFG).locate(observe(lab, people, 0.0))
    assert len(dets) == 2
    for p in people:
        assert min(np.linalg.norm(d.xy - p.xy) for d in dets) < 0.05


def test_frames_of_several_stamps_are_located_separately(lab):
    p = Person((2.0, 1.0), 1.75, R)
    blobs = observe(lab, [p], 1.0) + observe(lab, [p], 1.0 + 1 / 15)
    dets = Localiser(lab, CFG).locate(blobs)
    assert sorted(d.stamp for d in dets) == [1.0, 1.0 + 1 / 15]
    assert all(d.cameras == ("left", "right") for d in dets)


def test_blobs_of_unknown_cameras_and_nan_bearings_are_ignored(lab):
    from dataclasses import replace
    good = observe(lab, [Person((2.0, 1.0))], 0.0)
    bad = [replace(good[0], camera="nowhere"), replace(good[1], azimuth=float("nan"))]
    dets = Localiser(lab, CFG).locate(bad + good[:1])
    assert len(dets) == 1 and dets[0].cameras == ("left",)


def test_a_person_right_over_a_camera_gives_a_huge_uncertainty_not_an_exception():
    # degenerate bearing: the head straight above the lens (incidence ~0, azimuth meaningless)
    from safetyd.config import load_zones
    from safetyd.camera import FisheyeCamera
    from safetyd.localisation import Localiser
    from safetyd.types import Blob
    cfg = load_zones("zones/one_camera.yaml")
    cam = FisheyeCamera.from_config(cfg.cameras[0])
    loc = Localiser([cam], cfg.tracking)
    b = Blob(camera=cam.name, stamp=1.0, azimuth=0.3, incidence_top=0.0, incidence_bottom=1.6, area_px=5000,
             bbox_px=(200, 150, 240, 180), centroid_px=(320.0, 240.0), pattern_id=1)
    dets = loc.locate([b])
    assert len(dets) == 1
    d = dets[0]
    assert np.all(np.isfinite(d.cov)) and np.all(np.isfinite(d.xy))
    assert np.hypot(*(d.xy - cam.position_B[:2])) < 1.0          # over the camera, not somewhere else


def _reference_rows(loc, members, q, t_mean):
    """The measurement model's whitened rows and residuals (without the prior
    row), written from its definitions (_edge_incidence, _top_measurement, _wrap):
    the reference for Localiser._normal_sums, which writes them out."""
    from safetyd import localisation as L
    rows, res = [], []
    qx, qy, qh = q
    for b in members:
        R0, R1, R2 = loc._R_CB_list[b.camera]
        c = loc._c_B_list[b.camera]
        px, py, pz = qx - c[0], qy - c[1], qh - loc.r_head - c[2]
        s0 = R0[0] * px + R0[1] * py + R0[2] * pz
        s1 = R1[0] * px + R1[1] * py + R1[2] * pz
        s2 = R2[0] * px + R2[1] * py + R2[2] * pz
        rho2 = s0 * s0 + s1 * s1
        rho = math.sqrt(max(rho2, 1e-12))
        skew = L.SKEW_SPEED_MPS * abs(b.stamp - t_mean)
        sig_t = math.hypot(loc.sigma_theta, skew / rho)
        sig_a = math.hypot(loc.sigma_alpha, skew / max(math.sqrt(rho2 + s2 * s2), 1e-6))
        d = max(rho2, 1e-12)
        gx, gy = -s1 / d, s0 / d
        rows.append(((gx * R0[0] + gy * R1[0]) / sig_t, (gx * R0[1] + gy * R1[1]) / sig_t,
                     (gx * R0[2] + gy * R1[2]) / sig_t))
        res.append(L._wrap(b.azimuth - math.atan2(s1, s0)) / sig_t)
        alpha, g0, g1, g2 = L._edge_incidence(s0, s1, s2, loc.r_head, -1.0)
        if not (b.top_occluded and len(members) > 1):
            a_obs, sig_top = L._top_measurement(b, sig_a)
            rows.append(((g0 * R0[0] + g1 * R1[0] + g2 * R2[0]) / sig_top,
                         (g0 * R0[1] + g1 * R1[1] + g2 * R2[1]) / sig_top,
                         (g0 * R0[2] + g1 * R1[2] + g2 * R2[2]) / sig_top))
            res.append((a_obs - alpha) / sig_top)
        a_clip = loc._a_clip[b.camera]
        if b.incidence_bottom < a_clip:
            pz = loc.r - c[2]
            t0 = R0[0] * px + R0[1] * py + R0[2] * pz
            t1 = R1[0] * px + R1[1] * py + R1[2] * pz
            t2 = R2[0] * px + R2[1] * py + R2[2] * pz
            ab, g0, g1, g2 = L._edge_incidence(t0, t1, t2, loc.r, +1.0)
            if ab < a_clip:
                rows.append(((g0 * R0[0] + g1 * R1[0] + g2 * R2[0]) / sig_a,
                             (g0 * R0[1] + g1 * R1[1] + g2 * R2[1]) / sig_a, 0.0))
                res.append((b.incidence_bottom - ab) / sig_a)
    return rows, res


def _row_sums(rows, res):
    """A^T A's six entries and A^T e, accumulated row by row."""
    n = [0.0] * 9
    for (a0, a1, a2), e in zip(rows, res):
        for k, v in enumerate((a0 * a0, a0 * a1, a0 * a2, a1 * a1, a1 * a2, a2 * a2, a0 * e, a1 * e, a2 * e)):
            n[k] += v
    return tuple(n)


def test_the_written_out_measurement_model_equals_its_definitions_to_the_bit(lab):
    # _normal_sums writes out _edge_incidence and _top_measurement and accumulates A^T A, A^T e
    # without building A; its rows, residuals and sums must be the definitions' to the bit
    # (skewed stamps, occluded tops and clipped feet included)
    import dataclasses
    from safetyd import localisation as L
    loc = Localiser(lab, CFG)
    rng = np.random.default_rng(8)
    checked = 0
    for _ in range(200):
        xy = rng.uniform(-4, 4, 2)
        blobs = observe(lab, [Person(tuple(xy), float(rng.uniform(1.5, 2.0)), R)], 1.0, rng, sigma_deg=0.7)
        if not blobs:
            continue
        blobs = [dataclasses.replace(b, stamp=1.0 + float(rng.choice([0.0, 0.0, 0.03])),
                                     top_occluded=bool(rng.random() < 0.3)) for b in blobs]
        t_mean = L._mean([b.stamp for b in blobs])
        q = (float(xy[0] + rng.normal(0, 0.3)), float(xy[1] + rng.normal(0, 0.3)), float(rng.uniform(0.5, 2.5)))
        ref_rows, ref_res = _reference_rows(loc, blobs, q, t_mean)
        rows, res, n = loc._linearise(blobs, q, t_mean)
        assert rows[:-1] == ref_rows and res[:n] == ref_res and n == len(ref_res)
        assert tuple(loc._normal_sums(loc._plan(blobs, t_mean), *q)) == _row_sums(ref_rows, ref_res)
        checked += 1
    assert checked > 150


# --------------------------------------------------------------------------
# Width bound: a blob's azimuth span caps the height prior (module doc, "Width bound")
R_MAX = CFG.person_max_radius_m


def _range(d, cam):
    return float(np.hypot(*(d.xy - cam.position_B[:2])))


def _without_width(blobs):
    return [replace(b, half_width=math.nan) for b in blobs]


@pytest.mark.parametrize("xy,h", [((1.0, 0.3), 1.0), ((1.5, -0.5), 1.2), ((2.5, 1.0), 1.3), ((0.9, -1.2), 1.1)])
def test_the_width_bound_brings_a_short_person_seen_by_one_camera_near(one, xy, h):
    # one camera: the range comes from the head top and the height prior, so a short person reads far;
    # their blob is too wide for a person that far: the range is capped at r_max / sin(half width)
    cam, loc = one[0], Localiser(one, CFG)
    blobs = observe(one, [Person(xy, h, R)], 0.0, width=True)
    d_w, d_0 = loc.locate(blobs)[0], loc.locate(_without_width(blobs))[0]
    rho = float(np.hypot(*(np.array(xy) - cam.position_B[:2])))
    assert _range(d_0, cam) > 1.45 * rho                      # the height prior alone: far too far
    # at most the bound, which is r_max / r of the truth, and never nearer than the truth
    assert rho < _range(d_w, cam) <= R_MAX / R * rho + 1e-3
    assert d_w.h0 < CFG.person_height_m - 0.1 and abs(d_w.height_m - d_w.h0) < 0.05
    e = d_w.xy - np.array(xy)
    assert float(e @ np.linalg.solve(d_w.cov, e)) < 9.0       # the truth inside 3 sigma


@pytest.mark.parametrize("xy,h", [((3.0, -1.0), 1.75), ((1.0, 0.0), 1.75), ((4.0, 1.0), 1.6), ((2.0, 0.0), 1.95),
                                  ((-2.5, 2.0), 1.75)])
def test_the_width_bound_leaves_people_it_does_not_contradict_to_the_bit(one, lab, xy, h):
    for cams in (one, lab):
        loc = Localiser(cams, CFG)
        blobs = observe(cams, [Person(xy, h, R)], 0.0, width=True)
        d_w, d_0 = loc.locate(blobs), loc.locate(_without_width(blobs))
        assert len(d_w) == len(d_0) == 1
        assert d_w[0].xy.tobytes() == d_0[0].xy.tobytes() and d_w[0].cov.tobytes() == d_0[0].cov.tobytes()
        assert d_w[0].h0 == CFG.person_height_m


def test_no_width_bound_from_a_hidden_top_a_missing_width_or_r_max_zero(one):
    cam = one[0]
    blobs = observe(one, [Person((1.0, 0.3), 1.0, R)], 0.0, width=True)
    far = _range(Localiser(one, CFG).locate(_without_width(blobs))[0], cam)
    for variant, cfg in ((blobs, CFG.model_copy(update={"person_max_radius_m": 0.0})),
                         ([replace(b, top_occluded=True) for b in blobs], CFG),
                         ([replace(b, half_width=0.0) for b in blobs], CFG),
                         ([replace(b, half_width=math.radians(70.0)) for b in blobs], CFG)):
        d = Localiser(one, cfg).locate(variant)[0]
        assert d.h0 == CFG.person_height_m
        if not variant[0].top_occluded:
            assert _range(d, cam) == pytest.approx(far, abs=1e-9)


def test_one_camera_s_widened_blob_does_not_pull_a_person_two_cameras_see_near(lab):
    # a ghost of the background model joined to a person's blob in one camera makes it wider than any
    # person that far: the other camera's blob says otherwise, and the most lenient camera decides
    loc = Localiser(lab, CFG)
    xy = (-4.0, 2.9)
    blobs = observe(lab, [Person(xy, 1.78, 0.25)], 0.0, width=True)
    wide = [replace(b, half_width=2.3 * b.half_width) if b.camera == "right" else b for b in blobs]
    d_w, d_0 = loc.locate(wide), loc.locate(_without_width(blobs))
    assert len(d_w) == 1 and d_w[0].cameras == ("left", "right")
    assert d_w[0].h0 == CFG.person_height_m and np.array_equal(d_w[0].xy, d_0[0].xy)
    # both widened (two people side by side in both views): nearer, the safe side
    both = [replace(b, half_width=2.3 * b.half_width) for b in blobs]
    d_b = loc.locate(both)
    assert len(d_b) == 1 and d_b[0].h0 < CFG.person_height_m
    assert np.hypot(*d_b[0].xy) < np.hypot(*d_0[0].xy)


@pytest.mark.parametrize("r_head", [0.0, 0.1, 0.22])
def test_head_height_inverts_the_near_edge_of_the_head(r_head):
    # _head_height(rho, alpha, r_h) is the dz whose head sphere's near edge is seen at alpha
    from safetyd.localisation import _edge_incidence, _head_height
    rng = np.random.default_rng(1)
    for _ in range(200):
        rho, dz = rng.uniform(0.4, 6.0), rng.uniform(0.2, 2.0)
        alpha = _edge_incidence(rho, 0.0, dz, r_head, -1.0)[0]
        assert _head_height(rho, alpha, r_head) == pytest.approx(dz, abs=1e-6)


def test_widths_never_make_the_association_of_short_people_worse():
    # the rise of a cluster's chi-square when a blob joins is taken under one prior mean: the joined
    # cluster's (the width bound can give it another than the cluster's alone).  Short people (0.8-1.3 m)
    # seen by two to four cameras: with every width, with one camera's missing, or with none, the
    # splits into several people are never more than with none (taken under two prior means, a missing
    # width in the last camera split 69 of 283 against 53)
    # (without the short-person hypothesis, which takes most of these splits away: the next test)
    from blobsim import cameras as cams_of
    cams = cams_of("zones/four_cameras.yaml")
    loc = Localiser(cams, CFG.model_copy(update={"short_height_m": 0.0}))
    rng = np.random.default_rng(0)
    n = split_none = split_one_missing = split_all = 0
    for _ in range(300):
        xy = tuple(rng.uniform(-3, 3, 2))
        if math.hypot(*xy) < 0.8:
            continue
        blobs = observe(cams, [Person(xy, rng.uniform(0.8, 1.3), R)], 0.0, rng=rng, sigma_deg=0.7, width=True)
        seen = [c.name for c in cams if any(b.camera == c.name for b in blobs)]
        if len(seen) < 2:
            continue
        n += 1
        split_none += len(loc.locate(_without_width(blobs))) > 1
        split_one_missing += len(loc.locate([replace(b, half_width=math.nan) if b.camera == seen[-1] else b
                                             for b in blobs])) > 1
        split_all += len(loc.locate(blobs)) > 1
    assert n > 250 and split_none > 20
    assert split_one_missing <= split_none and split_all <= split_none


def test_the_short_person_hypothesis_keeps_short_people_whole_and_places_them_better():
    # short people (0.8-1.3 m) seen by two to four cameras, no widths: under the standing prior alone
    # the cameras' rays disagree with it, clusters split and the fits land far out; with the short
    # hypothesis (tracking.short_height_m) far fewer split and the fits are nearer the truth.
    # Standing people (1.6-1.9 m) keep the standing prior nearly always.
    from blobsim import cameras as cams_of
    cams = cams_of("zones/four_cameras.yaml")
    on, off = Localiser(cams, CFG), Localiser(cams, CFG.model_copy(update={"short_height_m": 0.0}))
    rng = np.random.default_rng(0)
    n = 0
    split, err, short_taken = {"on": 0, "off": 0}, {"on": [], "off": []}, 0
    n_standing = 0
    for k in range(600):
        xy = tuple(rng.uniform(-3, 3, 2))
        standing = k % 2 == 1
        h = rng.uniform(1.6, 1.9) if standing else rng.uniform(0.8, 1.3)
        if math.hypot(*xy) < 0.8:
            continue
        blobs = _without_width(observe(cams, [Person(xy, h, R)], 0.0, rng=rng, sigma_deg=0.7, width=True))
        if len({b.camera for b in blobs}) < 2:
            continue
        if standing:
            n_standing += 1
            d = on.locate(blobs)
            short_taken += any(x.h0 < CFG.person_height_m for x in d)
            continue
        n += 1
        for name, loc in (("on", on), ("off", off)):
            d = loc.locate(blobs)
            split[name] += len(d) > 1
            if len(d) == 1:
                err[name].append(float(np.hypot(*(d[0].xy - np.array(xy)))))
    assert n > 250 and n_standing > 250
    assert split["off"] > 40 and split["on"] < 0.3 * split["off"]
    # (measured: 45 -> 8 splits; median error 0.126 -> 0.095 m, p90 0.48 -> 0.35 m, over the unsplit fits)
    assert np.median(err["on"]) < 0.85 * np.median(err["off"])
    assert np.percentile(err["on"], 90) < 0.8 * np.percentile(err["off"], 90)
    assert short_taken < 0.05 * n_standing          # (measured: 0 of 281)


@pytest.mark.parametrize("rpy", [[10, 0, 0], [0, 5, 0], [3, 3, 0]])
def test_no_width_bound_from_a_tilted_camera(rpy):
    # the bound's geometry is an upright camera's: a tilted one (beyond 1 degree) gives none (a camera
    # tilted 10 degrees capped standing people 0.6 m under their height and placed them 2.8 m nearer)
    from safetyd.camera import FisheyeCamera
    from safetyd.config import load_zones
    z = load_zones("zones/one_camera.yaml")
    cam = FisheyeCamera.from_config(z.cameras[0].model_copy(update={"rpy_deg": rpy}))
    blobs = observe([cam], [Person((1.0, 0.3), 1.0, R)], 0.0, width=True)
    d = Localiser([cam], CFG).locate(blobs)[0]
    assert d.h0 == CFG.person_height_m
    yawed = FisheyeCamera.from_config(z.cameras[0].model_copy(update={"rpy_deg": [0, 0, 40]}))   # about the axis: upright
    assert Localiser([yawed], CFG).locate(observe([yawed], [Person((1.0, 0.3), 1.0, R)], 0.0, width=True))[0].h0 < 1.4


def test_no_width_bound_from_a_top_near_the_horizon(one):
    # beyond 80 degrees the cap would hold a blob fragment near the horizon (a leg, read 17 m out and
    # refused as outside the room) in the room with a spread of metres (pixel campaign c4-0017, a false stop)
    cam = one[0]
    far = Person((cam.position_B[0] + 4.0, 0.0), 1.0, R)                 # a 1.0 m person 4 m out: top at 82 deg
    (b,) = observe(one, [far], 0.0, width=True)
    assert b.incidence_top > math.radians(80.0)
    assert Localiser(one, CFG).locate([b])[0].h0 == CFG.person_height_m


def test_the_short_person_hypothesis_pays_its_odds_in_the_association():
    # two standing people at nearly one azimuth from both lab cameras; the left camera misses one of them.
    # Its blob of the other can pair with either of the right camera's: with the right partner under the
    # standing prior, or with the wrong one as a short person where the two rays cross, nearer the arm.
    # Unless the short pairing pays the hypothesis's prior odds in its cost, it undercuts the right one
    # (campaign run c2-0022: a ghost 1.6 m from the base, 1 m from anyone, stopped the arm).
    cams = cameras("zones/lab.yaml")
    loc = Localiser(cams, CFG)
    a, b = (3.4, 2.7), (2.2, 2.5)
    ghosts = frames = 0
    for seed in range(1, 6):
        rng = np.random.default_rng(seed)
        for k in range(200):
            blobs = observe(cams, [Person(a, 1.8, R), Person(b, 1.8, R)], k / 15, rng=rng, sigma_deg=0.7)
            left = [x for x in blobs if x.camera == "left"]
            if len(left) != 2 or sum(x.camera == "right" for x in blobs) != 2:
                continue
            frames += 1
            missed = left[k % 2]                              # the left camera misses one or the other
            for d in loc.locate([x for x in blobs if x is not missed]):
                if min(np.hypot(*(d.xy - np.array(a))), np.hypot(*(d.xy - np.array(b)))) > 0.8:
                    ghosts += 1
    # measured: 13 ghosts in 1000 frames (0 without the hypothesis; 29-36 per 200 frames with it but its
    # odds left out of the cost; 4 per 1000 with odds of 20 to 1): the hypothesis's price, near the arm
    assert frames > 900
    assert ghosts <= 25


def test_the_short_person_hypothesis_is_only_tried_with_cameras_near_the_arm_s_axis(tmp_path):
    # a fit nearer the cameras is nearer the arm only for cameras on the base: with two cameras out in the
    # room a short fit read a 1.5 m person 0.85 m from the arm 1.55 m from it (standing fit: 1.32 m)
    lab = Path("zones/lab.yaml").read_text()
    far = tmp_path / "far.yaml"
    far.write_text(lab.replace("[-0.35, 0.0, 0.45]", "[4.15, 0.0, 0.45]").replace("[0.35, 0.0, 0.45]", "[4.85, 0.0, 0.45]"))
    near_cams, far_cams = cameras("zones/lab.yaml"), cameras(str(far))
    assert [c.position_B[0] for c in far_cams] == [4.15, 4.85]
    taken = {}
    for name, cams, xy in (("near", near_cams, (-3.0, -3.4)), ("far", far_cams, (4.5 - 3.0, -3.4))):
        loc = Localiser(cams, CFG)
        rng = np.random.default_rng(2)
        dets = [d for k in range(60) for d in loc.locate(observe(cams, [Person(xy, 0.98, R)], k / 15, rng=rng,
                                                                   sigma_deg=0.7))]
        taken[name] = sum(d.h0 < CFG.person_height_m for d in dets if len(d.cameras) > 1) / len(dets)
    assert taken["near"] > 0.8 and taken["far"] == 0.0
