"""Kinematic model of the arm, read from the same URDF the simulator loads.

The daemon never asks the simulator where the arm is: it computes link poses
from joint encoder readings with this model, and builds FCL shapes from the
URDF's capsule collision elements (see safetyd.proximity).

Supported URDF subset: one serial chain of revolute and fixed joints, joint
origins with xyz/rpy, capsule/cylinder/sphere collision geometry on every
moving link (the base and links fixed to it may have any shape: they are
skipped, nothing there moves).  That is what a manipulator's URDF is;
anything else is refused with a clear error.  Every collision shape is
part of the arm the distance checks see: the PA10 model's mark spheres
have collision spheres for that reason.
"""

from __future__ import annotations

import hashlib
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from safetyd import geometry
from safetyd.types import FloatArray, LinkState

MARK_LINKS = ("mark0", "mark1", "mark2", "mark3", "mark4")
# colours of the mark's points, BGR uint8 as they appear in frames
MARK_COLOURS_BGR = {"mark0": (0, 255, 0), "mark1": (255, 0, 255), "mark2": (255, 255, 0),
                    "mark3": (0, 255, 255), "mark4": (255, 0, 0)}


_EYE4 = np.eye(4)
_KINEMATICS_CACHE: dict = {}        # (model signature, q bytes) -> ArmModel._kinematics(q)
_KINEMATICS_CACHE_SIZE = 8
_EYE4.flags.writeable = False       # copied, never written


def _rot_axis(axis: FloatArray, angle: float) -> FloatArray:
    """(4, 4) rotation by ``angle`` about unit ``axis`` (Rodrigues):
    R = I + sin(a) K + (1 - cos(a)) K^2,  K = skew(axis)."""
    K = geometry.skew(axis)
    X = np.eye(4)
    X[:3, :3] += math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)
    return X


@dataclass(frozen=True)
class Capsule:
    """A capsule in its link's frame: segment a-b along the link, radius."""
    link: str
    a_L: FloatArray
    b_L: FloatArray
    radius: float


@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str               # "revolute" | "fixed"
    parent: str
    child: str
    X_PJ: FloatArray        # joint origin in the parent link
    axis: FloatArray        # unit, joint frame
    lower: float
    upper: float
    max_velocity: float


def urdf_path(model: str) -> Path:
    """Path of a known model's URDF (e.g. "pa10") or a given .urdf path."""
    if model.endswith(".urdf"):
        return Path(model)
    return Path(str(resources.files("safetyd") / "models" / f"{model}.urdf"))


def _revolute_joints_moving(link: str, joints) -> set[str]:
    """Names of the revolute joints between the root and ``link`` (joints: the model's, any order)."""
    parent_of = {j.child: j for j in joints}
    moving = set()
    while link in parent_of:
        j = parent_of[link]
        if j.kind == "revolute":
            moving.add(j.name)
        link = j.parent
    return moving


class ArmModel:
    """Forward kinematics, capsules and Jacobians of a serial arm.

    ``q`` is (n,) joint positions of the revolute joints in chain order.
    """

    def __init__(self, joints: list[_Joint], capsules: list[Capsule], root: str, path: str):
        self._joints = joints
        self.capsules = capsules
        self.root = root
        self.path = path
        self.revolute = [j for j in joints if j.kind == "revolute"]
        self.joint_names = [j.name for j in self.revolute]
        self.n = len(self.revolute)
        self.lower = np.array([j.lower for j in self.revolute])
        self.upper = np.array([j.upper for j in self.revolute])
        self.max_velocity = np.array([j.max_velocity for j in self.revolute])
        self.link_names = [root] + [j.child for j in joints]
        self._index = {j.name: i for i, j in enumerate(self.revolute)}
        self._moves = {name: np.array([j.name in self._chain_of(name) for j in self.revolute], bool)
                       for name in self.link_names}
        # per joint, precomputed for link_poses: (parent, child, X_PJ, revolute index or None, K, K @ K)
        self._fk = []
        for j in joints:
            K = geometry.skew(j.axis)
            self._fk.append((j.parent, j.child, j.X_PJ, self._index.get(j.name) if j.kind == "revolute" else None,
                             K, K @ K))
        self._capsule_rows = [(c, np.flatnonzero(self._moves[c.link])) for c in capsules if c.link != root]
        self._revolute_children = [(j.child, j.axis) for j in self.revolute]
        # what the kinematics depend on (the key of the module-wide cache of recent poses)
        self._signature = hashlib.sha256(b"".join(
            [j.name.encode() + j.parent.encode() + j.child.encode() + j.X_PJ.tobytes() + j.axis.tobytes()
             for j in joints] + [c.link.encode() + c.a_L.tobytes() + c.b_L.tobytes() for c in capsules])).hexdigest()
        # (2 C, n, 1) bool: joint i moves capsule end point e (a and b of each capsule in turn)
        self._end_moves = np.repeat(np.array([self._moves[c.link] for c, _ in self._capsule_rows], bool)
                                    .reshape(-1, self.n), 2, axis=0)[:, :, None]

    # ------------------------------------------------------------------
    @staticmethod
    def load(model: str = "pa10") -> "ArmModel":
        """The model of a known arm or a URDF path.  Raises ValueError naming the
        file and the element for anything it cannot model (OSError for a file
        that cannot be read, xml ParseError for one that is not XML)."""
        path = urdf_path(model)
        root_el = ET.parse(path).getroot()
        try:
            order, capsules, root = ArmModel._parse(path, root_el)
        except (TypeError, AttributeError, KeyError, IndexError) as e:     # a missing element or attribute
            raise ValueError(f"{path}: malformed URDF ({type(e).__name__}: {e})") from None
        for jt in order:
            if not (np.isfinite(jt.X_PJ).all() and np.isfinite(jt.axis).all()):
                raise ValueError(f"{path}: joint {jt.name}: origin or axis is not a finite non-zero vector")
            if jt.kind == "revolute" and not (math.isfinite(jt.lower) and math.isfinite(jt.upper)
                                              and jt.lower <= jt.upper and math.isfinite(jt.max_velocity)
                                              and jt.max_velocity >= 0.0):
                raise ValueError(f"{path}: joint {jt.name}: limits must be finite, lower <= upper, velocity >= 0")
        for c in capsules:
            if not (np.shape(c.a_L) == (3,) and np.shape(c.b_L) == (3,) and np.isfinite(c.a_L).all()
                    and np.isfinite(c.b_L).all() and math.isfinite(c.radius)
                    and c.radius > 0.0):
                raise ValueError(f"{path}: link {c.link}: a collision shape needs a finite positive radius "
                                 "and finite ends")
        ArmModel._check_mark(path, order)
        ArmModel._check_visuals(path, root_el)
        return ArmModel(order, capsules, root, str(path))

    @staticmethod
    def _check_visuals(path, root_el) -> None:
        """Visual shapes are drawn by the pixel simulator (pybullet): one it cannot load (a capsule without
        a radius, a NaN origin) failed the replay with an internal error, so it is refused here."""
        def numbers(text, n):
            try:
                v = [float(x) for x in (text or "").split()]
            except ValueError:
                return None
            return v if len(v) == n and all(math.isfinite(x) for x in v) else None

        need = {"capsule": ("radius", "length"), "cylinder": ("radius", "length"), "sphere": ("radius",)}
        for link in root_el.findall("link"):
            for vis in link.findall("visual"):
                o = vis.find("origin")
                if o is not None and (numbers(o.get("xyz", "0 0 0"), 3) is None or numbers(o.get("rpy", "0 0 0"), 3) is None):
                    raise ValueError(f"{path}: link {link.get('name')}: visual origin needs three finite numbers "
                                     "each for xyz and rpy")
                g = vis.find("geometry")
                for shape in (list(g) if g is not None else []):
                    ok = True
                    if shape.tag in need:
                        ok = all((v := numbers(shape.get(a), 1)) is not None and v[0] > 0 for a in need[shape.tag])
                    elif shape.tag == "box":
                        ok = (v := numbers(shape.get("size"), 3)) is not None and min(v) > 0
                    if not ok:
                        raise ValueError(f"{path}: link {link.get('name')}: visual {shape.tag} needs finite positive "
                                         + ("size" if shape.tag == "box" else " and ".join(need[shape.tag])))

    @staticmethod
    def _check_mark(path, order) -> None:
        """The encoder cross-check finds the tool by its mark: a link ``tool``
        and the five points MARK_LINKS rigidly attached to it (no revolute
        joint between).  Without them no estimate ever comes and the arm
        would stay stopped (``pose_unverified``) for good: refused here."""
        parent = {jt.child: jt for jt in order}

        def moved_by(link: str) -> set[str]:
            return _revolute_joints_moving(link, order)

        if "tool" not in parent:
            raise ValueError(f"{path}: no link 'tool' (the end-effector frame the pose cross-check estimates, "
                             f"carrying the mark's points {', '.join(MARK_LINKS)})")
        missing = [n for n in MARK_LINKS if n not in parent]
        if missing:
            raise ValueError(f"{path}: the mark's points {', '.join(missing)} are missing (the pose cross-check "
                             f"needs all of {', '.join(MARK_LINKS)}, fixed to 'tool', with their colours)")
        loose = [n for n in MARK_LINKS if moved_by(n) != moved_by("tool")]
        if loose:
            raise ValueError(f"{path}: the mark's points {', '.join(loose)} are not rigidly attached to 'tool' "
                             "(a revolute joint between them)")

    @staticmethod
    def _parse(path, root_el):
        """(joints in chain order, capsules, root link) of a parsed URDF."""
        links = {l.get("name"): l for l in root_el.findall("link")}
        joints_by_parent: dict[str, _Joint] = {}
        children = set()
        for j in root_el.findall("joint"):
            kind = j.get("type")
            if kind not in ("revolute", "fixed"):
                raise ValueError(f"{path}: joint {j.get('name')}: type {kind!r} is not supported")
            o = j.find("origin")
            xyz = [float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
            rpy = [float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
            ax = j.find("axis")
            axis = np.array([float(v) for v in (ax.get("xyz") if ax is not None else "0 0 1").split()])
            lim = j.find("limit")
            lo, hi, vmax = (float(lim.get("lower", 0)), float(lim.get("upper", 0)),
                            float(lim.get("velocity", 0))) if lim is not None else (0.0, 0.0, 0.0)
            parent, child = j.find("parent").get("link"), j.find("child").get("link")
            if parent in joints_by_parent and kind == "revolute":
                raise ValueError(f"{path}: link {parent} has two moving children; only serial chains are supported")
            norm = float(np.linalg.norm(axis)) if len(axis) == 3 else 0.0
            if not norm > 1e-9:                  # (NaN fails too)
                raise ValueError(f"{path}: joint {j.get('name')}: axis {axis.tolist()} is not a direction")
            jt = _Joint(j.get("name"), kind, parent, child, geometry.pose_rpy(xyz, rpy), axis / norm, lo, hi, vmax)
            joints_by_parent.setdefault(parent, jt)
            if kind == "fixed" and joints_by_parent[parent] is not jt:
                # side branches (the mark's points) hang off a link: keep them all
                joints_by_parent[parent + "#" + jt.child] = jt
            children.add(child)
        roots = [n for n in links if n not in children]
        if len(roots) != 1:
            raise ValueError(f"{path}: expected one root link, found {roots}")
        # chain order: walk from the root along the (single) moving branch, then the fixed side branches
        order: list[_Joint] = []
        pending = [roots[0]]
        while pending:
            link = pending.pop(0)
            for key, jt in joints_by_parent.items():
                if key == link or key.startswith(link + "#"):
                    if jt not in order:
                        order.append(jt)
                        pending.append(jt.child)
        # links that move with a joint (everything but the root and what is fixed to it)
        moving: set[str] = set()
        for jt in order:
            if jt.kind == "revolute" or jt.parent in moving:
                moving.add(jt.child)
        capsules = []
        for name, l in links.items():
            for c in l.findall("collision"):
                g = c.find("geometry")
                known = [t for t in ("capsule", "cylinder", "sphere") if g is not None and g.find(t) is not None]
                if not known:
                    if name not in moving:       # the base and what is fixed to it: nothing there moves
                        continue
                    kinds = [e.tag for e in g] if g is not None else []
                    raise ValueError(f"{path}: link {name}: collision geometry {', '.join(kinds) or '(none)'} "
                                     "is not supported on a moving link (use capsules, cylinders or spheres: "
                                     "a shape left out would be invisible to the distance checks)")
                o = c.find("origin")
                xyz = np.array([float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()])
                rpy = [float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
                R = geometry.rot_rpy(*rpy)
                shape = g.find("capsule") if g.find("capsule") is not None else g.find("cylinder")
                if shape is not None:
                    half = 0.5 * float(shape.get("length"))
                    ax = R[:, 2]
                    capsules.append(Capsule(name, xyz - half * ax, xyz + half * ax, float(shape.get("radius"))))
                elif g.find("sphere") is not None:
                    capsules.append(Capsule(name, xyz, xyz, float(g.find("sphere").get("radius"))))
        # capsules in chain order (the root, then each joint's child in ``order``), not the file's order
        # of <link> elements, which carries no meaning: the arm mask widens the last link, the tool's
        rank = {n: k for k, n in enumerate([roots[0], *(jt.child for jt in order)])}
        capsules.sort(key=lambda c: rank.get(c.link, len(rank)))
        return order, capsules, roots[0]

    # ------------------------------------------------------------------
    def link_poses(self, q) -> dict[str, FloatArray]:
        """{link name: X_BL (4, 4)} for joint positions q (n,)."""
        return self._poses(q, self._fk)

    def _poses(self, q, fk) -> dict[str, FloatArray]:
        # the same products as X_parent @ X_PJ @ _rot_axis(axis, q_i), with skew(axis) and its square
        # precomputed (identical values, a third of the cost)
        q = np.asarray(q, dtype=float)
        poses = {self.root: _EYE4.copy()}
        sin, cos = math.sin, math.cos
        for parent, child, X_PJ, k, K, KK in fk:
            X = poses[parent] @ X_PJ
            if k is not None:
                a = q[k]
                R = _EYE4.copy()
                R[:3, :3] += sin(a) * K + (1.0 - cos(a)) * KK
                X = X @ R
            poses[child] = X
        return poses

    def joint_frames(self, q, poses: dict | None = None) -> list[tuple[FloatArray, FloatArray]]:
        """[(origin (3,), axis (3,))] of each revolute joint in the base frame."""
        poses = self.link_poses(q) if poses is None else poses
        # the child frame coincides with the joint frame
        return [(poses[j.child][:3, 3].copy(), poses[j.child][:3, :3] @ j.axis) for j in self.revolute]

    def _chain_of(self, link: str) -> set[str]:
        """Names of the revolute joints that move ``link``."""
        return _revolute_joints_moving(link, self._joints)

    def jacobian(self, q, link: str, p_L=(0.0, 0.0, 0.0)) -> FloatArray:
        """(6, n) geometric Jacobian of point p_L on ``link``: rows (v, w) in
        the base frame, so that [v; w] = J @ qdot."""
        poses = self.link_poses(q)
        p_B = geometry.transform_points(poses[link], np.asarray(p_L, dtype=float))
        J = np.zeros((6, self.n))
        for i, (o, z) in enumerate(self.joint_frames(q, poses)):
            if self._moves[link][i]:
                # v_i = z_i x (p - o_i),  w_i = z_i
                J[:3, i] = np.cross(z, p_B - o)
                J[3:, i] = z
        return J

    def tool_pose(self, q) -> FloatArray:
        return self.link_poses(q)["tool"]

    def mark_points(self, q) -> dict[str, FloatArray]:
        """{mark point name: (3,) position in the base frame}."""
        poses = self.link_poses(q)
        return {n: poses[n][:3, 3].copy() for n in MARK_LINKS if n in poses}

    def mark_points_tool(self) -> dict[str, FloatArray]:
        """The mark's points in the tool frame (fixed)."""
        poses = self.link_poses(np.zeros(self.n))
        X_TB = geometry.invert(poses["tool"])
        return {n: geometry.transform_points(X_TB, poses[n][:3, 3]) for n in MARK_LINKS if n in poses}

    def link_states(self, q, qdot_nominal) -> list[LinkState]:
        """Every collision capsule in the base frame, with the velocity of its
        end points for joint velocities ``qdot_nominal`` (n,)."""
        return self._link_states(self._kinematics(q), qdot_nominal)

    def link_states_and_poses(self, q, qdot) -> tuple[list[LinkState], dict[str, FloatArray]]:
        """``(link_states(q, qdot), link_poses(q))`` from one forward-kinematics
        pass.  The poses are shared with later calls at the same q: read-only."""
        kin = self._kinematics(q)
        return self._link_states(kin, qdot), dict(kin[0])

    def _kinematics(self, q) -> tuple:
        """(poses, joint origins O (n, 3), joint axes Z (n, 3), capsule end points (2 C, 3)) at q,
        all read-only.  The last few q are kept (module-wide, for models with the same
        kinematics): the daemon (encoder q) and the simulator's truth (true q) ask for the
        same pose every cycle unless an encoder is biased."""
        q = np.asarray(q, dtype=float)
        key = (self._signature, q.tobytes())
        kin = _KINEMATICS_CACHE.get(key)
        if kin is None:
            poses = self._poses(q, self._fk)
            # joint frames (as joint_frames): origin and axis of each revolute joint in the base frame
            O = np.array([poses[child][:3, 3] for child, _ in self._revolute_children])          # (n, 3)
            Z = np.array([poses[child][:3, :3] @ axis for child, axis in self._revolute_children])
            ends = []
            for c, _ in self._capsule_rows:   # the mobile base does not move relative to the base frame
                X = poses[c.link]
                R_T, p = X[:3, :3].T, X[:3, 3]
                ends.append(c.a_L @ R_T + p)
                ends.append(c.b_L @ R_T + p)
            P = np.array(ends)                                                   # (2 C, 3)
            for X in (*poses.values(), O, Z, P):
                X.flags.writeable = False
            kin = (poses, O, Z, P)
            if len(_KINEMATICS_CACHE) >= _KINEMATICS_CACHE_SIZE:
                _KINEMATICS_CACHE.clear()
            _KINEMATICS_CACHE[key] = kin
        return kin

    def _link_states(self, kin, qdot_nominal) -> list[LinkState]:
        _, O, Z, P = kin
        qd = np.asarray(qdot_nominal, dtype=float)
        W = Z * qd[:, None]                                                  # (n, 3) z_i qd_i
        # v(p) = sum_i (z_i qd_i) x (p - o_i) over the joints that move the link (a prefix of the
        # chain: the other joints' terms are exact zeros, added after them), all end points at once
        Wm = np.where(self._end_moves, W[None, :, :], 0.0)                    # (2 C, n, 3)
        V = geometry.cross(Wm, P[:, None, :] - O[None, :, :]).sum(axis=1)    # (2 C, 3)
        E = P.copy()                                                         # the caller's own end points
        ends, vels = list(E), list(V)       # row views, the same as E[k] and V[k], without the indexing
        return [LinkState(c.link, a, b, c.radius, va, vb)
                for (c, _), a, b, va, vb in zip(self._capsule_rows, ends[0::2], ends[1::2], vels[0::2], vels[1::2])]

    def clip(self, q) -> FloatArray:
        return np.clip(np.asarray(q, dtype=float), self.lower, self.upper)


def capsule_angular_speeds(model: ArmModel, q, qdot) -> FloatArray:
    """(C,) |omega| (rad/s) of the link of each capsule, in the order of ``model.link_states(q, qdot)``:
    omega_link = sum of z_i qdot_i over the revolute joints that move the link (z_i: joint axis in the
    base frame).  A NaN or inf in qdot (or q) propagates to every link: nothing is read as at rest."""
    _, _, Z, _ = model._kinematics(q)
    M = _CAPSULE_MOVES.get(model._signature)
    if M is None:
        M = np.array([model._moves[c.link] for c, _ in model._capsule_rows], dtype=float).reshape(-1, model.n)
        _CAPSULE_MOVES[model._signature] = M
    W = Z * np.asarray(qdot, dtype=float)[:, None]                        # (n, 3)
    if not np.isfinite(W).all():
        return np.full(len(M), np.nan)
    Om = M @ W                                                           # (C, 3)
    return np.sqrt((Om * Om).sum(axis=1))


_CAPSULE_MOVES: dict = {}           # model signature -> (C, n) 1.0 where joint i moves capsule c's link
