"""Which floor positions the cameras see past the arm, this cycle.

This is the negative evidence that lets the tracker drop a coasting track
last seen near the arm (safetyd.tracking): when a ready camera has a clear
view of the place the person was last seen and reports nobody there for
``tracking.coast_visible_s``, the person is not there any more.  Without it
such a track is kept until seen again, and a person who turned while walking
past the arm (a new track takes them over) left an orphan whose growing Z_d
held the arm in STOP indefinitely (campaign F4).

A person standing at floor point (x, y) counts as seen by a camera when the
sight lines from the camera's centre to two points of the prior person's
axis, at chest and head height, both pass at least ``margin_m`` outside every
arm link capsule.  The test is geometric only; whether perception actually
detects a visible person is perception's job (its miss rate is what
``coast_visible_s`` allows for).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from safetyd.types import FloatArray, LinkState

_T = np.linspace(0.02, 0.98, 24)          # samples along a sight line


class LineOfSight:
    """cameras: {name: (3,) centre in the base frame}.  ``update`` once a
    cycle with the arm's link capsules and the cameras whose perception is
    ready; ``sees(xy)`` then answers for that cycle."""

    def __init__(self, cameras: Mapping[str, Sequence[float]], body_heights_m: Sequence[float] = (1.0, 1.5),
                 margin_m: float = 0.05):
        self._cams = {n: np.asarray(c, float).reshape(3) for n, c in cameras.items()}
        self.heights = tuple(float(h) for h in body_heights_m)
        self.margin = float(margin_m)
        self._ready: list[FloatArray] = []
        self._a = np.zeros((0, 3))
        self._ab = np.zeros((0, 3))
        self._ab2 = np.zeros(0)
        self._r = np.zeros(0)

    def update(self, links: Iterable[LinkState], ready_cameras: Iterable[str]) -> None:
        links = list(links)
        self._ready = [self._cams[n] for n in ready_cameras if n in self._cams]
        self._a = np.array([l.a for l in links], float).reshape(-1, 3)
        self._ab = np.array([l.b for l in links], float).reshape(-1, 3) - self._a
        self._ab2 = np.maximum(np.einsum("ij,ij->i", self._ab, self._ab), 1e-12)
        self._r = np.array([l.radius for l in links], float) + self.margin

    def sees(self, xy: Sequence[float]) -> bool:
        """Does at least one ready camera see the person at floor point xy
        (both body points) past the arm?"""
        if not self._ready:
            return False
        targets = np.array([[float(xy[0]), float(xy[1]), h] for h in self.heights])       # (H, 3)
        for c in self._ready:
            if len(self._r) == 0:
                return True
            # points along the sight lines c -> target: (H, T, 3)
            pts = c[None, None, :] + (targets - c)[:, None, :] * _T[None, :, None]
            rel = pts[:, :, None, :] - self._a[None, None, :, :]                            # (H, T, L, 3)
            s = np.clip(np.einsum("htlk,lk->htl", rel, self._ab) / self._ab2, 0.0, 1.0)
            d = np.linalg.norm(rel - s[..., None] * self._ab[None, None, :, :], axis=-1)   # (H, T, L)
            if not np.any(d < self._r[None, None, :]):
                return True
        return False
