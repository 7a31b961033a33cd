"""People inside the fixed zones of the zone file (cylinders and boxes).

A person occupies the upright capsule of their track (radius ``radius_m``
inflated by ``z_d``, from the floor to ``height_m``).  A zone is hit when the
person's footprint disc overlaps the zone's footprint and their vertical
extents overlap.  ``margin`` grows the disc: the supervisor uses
``restart.hysteresis_m`` as the release margin, so a zone is only left once
the person is that much clear of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from safetyd.config import BoxZone, CylinderZone
from safetyd.types import Track

Zone = CylinderZone | BoxZone


@dataclass(frozen=True)
class ZoneHit:
    """One person inside one zone."""

    zone: str
    kind: str              # "protective" | "warning"
    track_id: int
    speed_scale: float     # the zone's cap (warning zones)


def footprint_overlaps(zone: Zone, xy, r: float) -> bool:
    """True when the disc of radius r at xy (m, base frame) overlaps the zone's footprint."""
    if isinstance(zone, CylinderZone):
        return math.hypot(xy[0] - zone.center_m[0], xy[1] - zone.center_m[1]) <= zone.radius_m + r
    dx = max(zone.min_m[0] - xy[0], 0.0, xy[0] - zone.max_m[0])
    dy = max(zone.min_m[1] - xy[1], 0.0, xy[1] - zone.max_m[1])
    return math.hypot(dx, dy) <= r


def vertical_overlaps(zone: Zone, height_m: float) -> bool:
    """A person spans z in [0, height_m]; cylinders stand on the floor up to height_m."""
    if isinstance(zone, CylinderZone):
        return True
    return zone.min_m[2] <= height_m and zone.max_m[2] >= 0.0


def contains(zone: Zone, track: Track, margin: float = 0.0) -> bool:
    """True when the track's inflated capsule (grown by margin) is inside or touches the zone."""
    r = track.radius_m + track.z_d + margin
    return vertical_overlaps(zone, track.height_m) and footprint_overlaps(zone, track.xy, r)


def gap(zone: Zone, track: Track) -> float:
    """How far (m) the track's inflated footprint disc is from touching the zone's
    footprint (<= 0: inside or touching); inf when the vertical extents miss."""
    if not vertical_overlaps(zone, track.height_m):
        return math.inf
    x, y = float(track.xy[0]), float(track.xy[1])
    r = track.radius_m + track.z_d
    if isinstance(zone, CylinderZone):
        return math.hypot(x - zone.center_m[0], y - zone.center_m[1]) - zone.radius_m - r
    dx = max(zone.min_m[0] - x, 0.0, x - zone.max_m[0])
    dy = max(zone.min_m[1] - y, 0.0, y - zone.max_m[1])
    return math.hypot(dx, dy) - r


def hits(zones: Sequence[Zone], tracks: Sequence[Track], margin: float = 0.0) -> tuple[ZoneHit, ...]:
    """Every (zone, person) overlap, zones in file order."""
    return tuple(ZoneHit(z.name, z.kind, t.id, float(z.speed_scale))
                 for z in zones for t in tracks if contains(z, t, margin))


def hits_with_release(zones: Sequence[Zone], tracks: Sequence[Track],
                      margin: float) -> tuple[tuple[ZoneHit, ...], tuple[ZoneHit, ...]]:
    """(hits, hits with the disc grown by margin), each gap computed once."""
    entry: list[ZoneHit] = []
    held: list[ZoneHit] = []
    for z in zones:
        for t in tracks:
            g = gap(z, t)
            if g <= margin:
                h = ZoneHit(z.name, z.kind, t.id, float(z.speed_scale))
                held.append(h)
                if g <= 0.0:
                    entry.append(h)
    return tuple(entry), tuple(held)
