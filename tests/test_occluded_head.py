"""A head hidden behind the arm, seen by one camera for many frames: the track stays honest.

When the arm hides a person's head from the only camera that sees them, the blob's top is the
highest body point the camera sees past the arm (``Blob.top_occluded``): the person is at most
as far as that top says, anywhere nearer.  The localiser keeps the value with a spread whose
3 sigma reaches the camera's axis (docs/tracking.md).  The worry was that the tracker, taking each
frame as independent noise, would narrow the track's spread around the far end over many frames.
These runs check it does not: over 10 s of occluded frames the person stays inside the track's
3-sigma disc (Z_d) in every frame, and keeps one track.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from blobsim import Person, cameras, project
from safetyd.config import TrackingConfig
from safetyd.localisation import Localiser
from safetyd.tracking import Tracker

R = 0.22
CFG = TrackingConfig(person_radius_m=R, head_radius_m=R, bearing_sigma_deg=0.7, incidence_sigma_deg=0.7)
FPS, SECONDS = 15, 10.0


@pytest.fixture(scope="module")
def front():
    return cameras("zones/one_camera.yaml")     # one camera at (0.35, 0, 0.45); the arm's axis at the origin


def _run(cams, xy, height, drop, clear_frames, seed):
    """(worst |track - truth| / Z_d, most tracks at once, smallest Z_d while occluded, last Z_d)."""
    rng = np.random.default_rng(seed)
    loc, trk = Localiser(cams, CFG), Tracker(CFG)
    worst, most, zd_occluded, zd = 0.0, 0, np.inf, np.nan
    for k in range(int(FPS * SECONDS)):
        t = k / FPS
        occluded = k >= clear_frames
        # the top the camera sees: the head's, or (hidden) a body point `drop` lower, flagged
        b = project(cams[0], Person(xy, height - (drop if occluded else 0.0), R), t)
        noise = np.radians(0.5) * rng.standard_normal(2)
        b = dataclasses.replace(b, top_occluded=occluded, azimuth=b.azimuth + noise[0],
                                incidence_top=b.incidence_top + noise[1])
        trk.update(loc.locate([b]))
        tracks = trk.tracks_at(t)
        most = max(most, len(tracks))
        tr = tracks[0]
        zd = tr.z_d
        worst = max(worst, float(np.hypot(*(tr.xy - xy))) / zd)
        if occluded:
            zd_occluded = min(zd_occluded, zd)
    return worst, most, zd_occluded, zd


@pytest.mark.parametrize("xy", [(-1.0, 0.0), (-1.5, 0.4), (-3.5, 0.4)])     # behind the arm from the camera
@pytest.mark.parametrize("height,drop", [(1.75, 0.2), (1.75, 0.9), (1.95, 0.2), (1.5, 0.7)])
@pytest.mark.parametrize("clear_frames", [0, 15])          # hidden from the first frame, or after 1 s in view
def test_a_head_hidden_for_10_s_stays_inside_the_tracks_3_sigma(front, xy, height, drop, clear_frames):
    for seed in range(2):
        worst, most, zd_occluded, zd_end = _run(front, xy, height, drop, clear_frames, seed)
        assert most == 1
        assert worst < 1.0, f"truth outside Z_d: |error| / Z_d = {worst:.2f}"


def test_hidden_frames_do_not_narrow_the_spread_the_frames_in_view_left(front):
    # each hidden frame's bound reaches the camera's axis, so it carries little range: over 9 s of
    # them the person keeps one track (a narrowed bound would pull it to the far end, and a second
    # track would take the person over, the first coasting on), whose Z_d stays within 10 % of that
    # of a track kept in view the whole time (it cannot be smaller, with less informative frames),
    # and grows
    _, most_view, _, zd_view = _run(front, (-1.5, 0.4), 1.75, 0.0, int(FPS * SECONDS), 0)       # never hidden
    worst, most, zd_hidden_min, zd_hidden_end = _run(front, (-1.5, 0.4), 1.75, 0.9, 15, 0)     # hidden after 1 s
    assert most_view == 1 and most == 1
    assert worst < 1.0
    assert zd_hidden_min >= 0.9 * zd_view
    assert 2.0 * zd_view < zd_hidden_end < 15.0 * zd_view
