"""The simulated cell: room, arm, people, lights, faults and fisheye cameras.

    world = World(spec)
    world.apply(command)            # the daemon's command (arrival time = world.t)
    world.step_to(t)                # fixed control steps at spec.physics_hz
    world.joint_state()             # encoder reading (with encoder faults), stamp = world.t
    world.render("left")            # the sensor image now (lighting, noise, image faults)
    world.person_masks()            # {camera: (H, W) bool} pixels that show a person, now
    world.ground_truth()            # people capsules, true arm links and speeds, now
    world.enable_frames(True)       # capture frames at frame_rate_hz while stepping
    world.take_captures()           # [CapturedFrame], oldest first, since the last call

The arm is kinematic: at every step (1 / physics_hz) the controller
(sim.arm.ArmController: task, speed scale, braking ramp, deceleration and
joint-speed caps, dead-man) gives the joint velocities and the joints move by
exactly v dt, stopping at the URDF's joint range.  (Until issue 6 pybullet's
velocity motors integrated them with 2000 Nm and gravity; they followed the
commanded velocities within 0.005 rad/s, so the dynamics added nothing but a
cost.)

pybullet is only the renderer: its scene (the room, the arm's visual model,
the people's bodies, the fisheye renderers and sensor models) is built on the
first image asked for, and the arm's joints and the people are copied into it
before each render.  The ``detections`` fidelity never renders, so it never
builds one.

Frames are captured at t_k = k / frame_rate_hz for every camera (the step
that reaches t_k), with stamp t_k and seq k; capture renders only when a
frame is due and only while frames are enabled.  One pybullet client per
World, p.DIRECT.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as p

from safetyd.arm_model import ArmModel
from safetyd.camera.fisheye import FisheyeCamera
from safetyd.types import Command, Frame, JointState

from sim.arm import ArmController, make_task
from sim.faults import Faults
from sim.fisheye_render import FisheyeRenderer
from sim.ground_truth import GroundTruth, link_speeds, person_truth
from sim.lighting import SensorModel, level_at
from sim.people import People
from sim.room import build_room, load_arm
from sim.spec import WorldSpec


@dataclass(frozen=True)
class CapturedFrame:
    """A frame and the truth that goes with it.  person_mask: (H, W) bool;
    person_ids: (H, W) int16, index into spec.humans + 1 (0: no person)."""

    frame: Frame
    person_mask: np.ndarray
    person_ids: np.ndarray


class _RenderScene:
    """The pybullet side of a World: built once, on the first render."""

    def __init__(self, world: "World"):
        spec = world.spec
        self.client = c = p.connect(p.DIRECT)
        # static room: render once per camera, then park it (see sim.room.Room)
        self.room = build_room(c, spec.room_size_m)
        self.renderers = {n: FisheyeRenderer(cam, spec.face_px, spec.supersample) for n, cam in world.cameras.items()}
        for r in self.renderers.values():
            r.capture_background(c)
        self.room.park()
        self.arm_id = load_arm(c, spec.zones.robot.model)
        self.joint_indices = [i for i in range(p.getNumJoints(self.arm_id, physicsClientId=c))
                              if p.getJointInfo(self.arm_id, i, physicsClientId=c)[2] == p.JOINT_REVOLUTE]
        assert len(self.joint_indices) == world.model.n
        world.people.attach(c)
        self.person_index = {b.body_id: i + 1 for i, b in enumerate(world.people.bodies)}
        # body unique ids are small integers: a lookup table maps them to person indices
        self.lut = np.zeros(max(self.person_index, default=0) + 2, dtype=np.int16)
        for b, i in self.person_index.items():
            self.lut[b] = i
        self.sensors = {n: SensorModel((cam.height, cam.width), spec.seed, i, spec.sensor_noise_sigma,
                                       self.renderers[n].circle)
                        for i, (n, cam) in enumerate(world.cameras.items())}
        self.synced_step = -1

    def sync(self, world: "World") -> None:
        """Copy the arm's joints and the people's positions into pybullet."""
        if self.synced_step == world.step_count:
            return
        c = self.client
        for j, q, qd in zip(self.joint_indices, world._q, world._qd):
            p.resetJointState(self.arm_id, j, q, qd, physicsClientId=c)
        world.people.sync_bodies()
        self.synced_step = world.step_count

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None


class World:
    def __init__(self, spec: WorldSpec):
        self.spec = spec
        zones = spec.zones
        self.dt = 1.0 / float(spec.physics_hz)
        self.cameras = {cc.name: FisheyeCamera.from_config(cc) for cc in zones.cameras}
        self.camera_names = tuple(self.cameras)
        # arm
        self.model = ArmModel.load(zones.robot.model)
        self.controller = ArmController(self.model, make_task(spec.arm_task, self.model.n),
                                        zones.robot.stopping_time_s, spec.dead_man_s)
        # joint positions, velocities and the nominal velocities: lists of floats (stepped 240 times a second)
        self._q = np.asarray(self.controller.initial_q(), dtype=float).tolist()
        self._qd = [0.0] * self.model.n
        self._v_nominal = [0.0] * self.model.n
        self._lower, self._upper = np.asarray(self.model.lower, float).tolist(), np.asarray(self.model.upper, float).tolist()
        # people, light, faults; the pybullet scene (renderers, sensors) on the first render
        self.people = People(None, spec.humans, spec.room_size_m)
        self.faults = Faults(spec.faults, self.camera_names, self.model.n)
        self._scene: _RenderScene | None = None
        self._closed = False
        # time
        self.step_count = 0
        self.t = 0.0
        self.frame_period = 1.0 / float(spec.frame_rate_hz)
        self._next_frame = 0                    # index k of the next frame time
        self._frames_enabled = False
        self._captures: list[CapturedFrame] = []
        self._frame_listeners: list = []
        self._step_listeners: list = []
        self._last_delivered: dict[str, CapturedFrame] = {}
        self._cache: dict = {}
        self.people.update(0.0)

    # ------------------------------------------------------------------
    # the pybullet render scene (lazy)
    def _render_scene(self) -> _RenderScene:
        if self._closed:
            raise RuntimeError("the world is closed")
        if self._scene is None:
            self._scene = _RenderScene(self)
        self._scene.sync(self)
        return self._scene

    @property
    def client(self) -> int:
        """The pybullet client of the render scene, synced to now (built if needed)."""
        return self._render_scene().client

    @property
    def renderers(self) -> dict[str, FisheyeRenderer]:
        return self._render_scene().renderers

    @property
    def sensors(self) -> dict[str, SensorModel]:
        return self._render_scene().sensors

    @property
    def person_index(self) -> dict[int, int]:
        """{pybullet body id: index into spec.humans + 1}."""
        return self._render_scene().person_index

    def close(self) -> None:
        if self._scene is not None:
            self._scene.close()
            self._scene = None
        self._closed = True

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------
    # time
    def step_to(self, t: float) -> None:
        """Advance to time t in fixed steps (the last step reached is the one
        at or just past t - dt/2).  Each step: the controller's velocities
        from the joints now, then q += v dt, held inside the joint range (a
        joint held at a bound gets the velocity that reached it).  In floats,
        joint by joint: the values of the same array expressions.  A
        controller with only ``step`` (ControlOutput arrays) works too."""
        dt = self.dt
        lo, hi = self._lower, self._upper
        ctl = self.controller
        values = getattr(ctl, "step_values", None)
        while self.t + 0.5 * dt <= t:
            q0 = self._q
            if values is not None:
                v, self._v_nominal, _ = values(q0, self.t, dt)
            else:
                out = ctl.step(np.array(q0), self.t, dt)
                v, self._v_nominal = out.v_cmd.tolist(), out.v_nominal.tolist()
            q = [a + b * dt for a, b in zip(q0, v)]
            v = list(v)                          # (the controller keeps its own as the last command)
            for j, (x, l, h) in enumerate(zip(q, lo, hi)):
                if x > h or x < l:               # np.clip, and the velocity that reaches the bound
                    q[j] = h if x > h else l
                    v[j] = (q[j] - q0[j]) / dt
            self._q, self._qd = q, v
            self.step_count += 1
            self.t = self.step_count * dt
            self._cache.clear()
            self._capture_due()
            for fn in self._step_listeners:
                fn()
        self.people.update(self.t)

    def _capture_due(self) -> None:
        while self._next_frame * self.frame_period <= self.t + 1e-9:
            k = self._next_frame
            self._next_frame += 1
            if not (self._frames_enabled or self._frame_listeners):
                continue
            self.people.update(self.t)
            stamp = k * self.frame_period
            if self._frames_enabled:
                for name in self.camera_names:
                    cf = self._capture(name, k, stamp)
                    if cf is not None:
                        self._captures.append(cf)
            for fn in self._frame_listeners:
                fn(k, stamp)

    def _capture(self, name: str, k: int, stamp: float) -> CapturedFrame | None:
        kinds = self.faults.camera_faults(name, self.t)
        if "dropout" in kinds:
            return None
        if "freeze" in kinds and name in self._last_delivered:
            return self._last_delivered[name]          # same image, same seq, same stamp
        img = self.render(name)
        ids = self._person_ids(name)
        cf = CapturedFrame(Frame(name, k, stamp, img), ids > 0, ids)
        self._last_delivered[name] = cf
        return cf

    def add_step_listener(self, fn) -> None:
        """Call ``fn()`` after every fixed step (the world is at that step's time; people are moved
        there only when asked: ``self.people.update(self.t)``)."""
        self._step_listeners.append(fn)

    def add_frame_listener(self, fn) -> None:
        """Call ``fn(k, stamp)`` at every frame time (the world is at that
        instant; e.g. sim.detections samples its blobs there)."""
        self._frame_listeners.append(fn)

    def enable_frames(self, on: bool = True) -> None:
        self._frames_enabled = bool(on)

    def take_captures(self) -> list[CapturedFrame]:
        out, self._captures = self._captures, []
        return out

    # ------------------------------------------------------------------
    # arm
    def _true_joints(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self._q), np.array(self._qd)

    def apply(self, command: Command) -> None:
        self.controller.receive(command, self.t)

    def joint_state(self) -> JointState:
        q, qd = self._true_joints()
        return JointState(stamp=self.t, positions=q + self.faults.encoder_bias(self.t), velocities=qd,
                          nominal_velocities=np.array(self._v_nominal))

    # ------------------------------------------------------------------
    # light and images
    def light_level(self, t: float | None = None) -> float:
        return level_at(self.spec.lighting, self.t if t is None else t)

    def _raw(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        key = ("raw", name)
        if key not in self._cache:
            sc = self._render_scene()
            self._cache[key] = sc.renderers[name].render(sc.client, True)
        return self._cache[key]

    def render(self, camera: str) -> np.ndarray:
        """(H, W, 3) uint8 BGR: the sensor's image now, with lighting, sensor
        noise and the image faults (noise, blackout)."""
        kinds = self.faults.camera_faults(camera, self.t)
        cam = self.cameras[camera]
        if "blackout" in kinds:
            return np.zeros((cam.height, cam.width, 3), dtype=np.uint8)
        raw, _ = self._raw(camera)
        sensor = self._render_scene().sensors[camera]
        return sensor.apply(raw, self.light_level(), self.step_count, self.faults.noise_sigma(camera, self.t))

    def _person_ids(self, camera: str) -> np.ndarray:
        _, body = self._raw(camera)
        lut = self._render_scene().lut
        return lut[np.clip(body, -1, len(lut) - 2)]        # body -1 -> lut[-1] = 0

    def person_masks(self) -> dict[str, np.ndarray]:
        """{camera: (H, W) bool} pixels that show a person now."""
        return {n: self._person_ids(n) > 0 for n in self.camera_names}

    # ------------------------------------------------------------------
    def ground_truth(self) -> GroundTruth:
        if "truth" in self._cache:
            return self._cache["truth"]
        q, qd = self._true_joints()
        links, poses = self.model.link_states_and_poses(q, qd)
        links = tuple(links)
        people = tuple(person_truth(b.spec.id, b.xy, b.v, b.spec.height_m, b.spec.radius_m, b.in_room)
                       for b in self.people.bodies)
        tool = poses["tool"][:3, 3].copy()
        gt = GroundTruth(self.t, people, q, qd, links, link_speeds(links), tool,
                         math.atan2(tool[1], tool[0]), self.light_level())
        self._cache["truth"] = gt
        return gt
