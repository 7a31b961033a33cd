"""Cameras processed in parallel on worker processes.

Threads (``safetyd.perception.parallel``) give no speed-up: about half of a
frame's perception is Python holding the GIL.  Here the cameras are split
into ``workers`` lanes: the first lane's cameras are processed in the
caller's process, each other lane's in a worker process that holds those
cameras' ``CameraPerception``, so the cameras of a cycle run on separate
cores.  The caller sends the workers their frames, processes its own lane,
then collects the workers' outputs.

- Frames travel through shared memory: each worker camera has ``SLOTS`` frame-sized
  slots, written in turn by the caller, so the slot a worker reads this cycle
  and the one its pipeline keeps as the previous frame are never the one
  being written.  A frame of another shape or type than the camera's (which
  the pipeline refuses with its own message) is sent through the pipe.
  Only the small messages (slot, seq, stamp, the arm's link capsules as
  lists of floats, the outputs) are pickled: sending the image itself costs
  ~1.6 ms a round trip, the links as numpy arrays ~0.2 ms.
- The workers are started by ``prepare`` when the daemon builds its
  pipelines (a worker takes 1-2 s to start, which no cycle may spend), and
  kept across a reload: new pipelines are sent to the running workers.
  They start with SIGHUP and SIGINT blocked, as does the resource tracker:
  those signals are the daemon's, and one sent to the whole process group
  must not kill a worker.
- The worker lanes' pipelines are moved to the workers once, when the set of
  pipelines changes (the daemon built new ones for a new configuration).
  From then on the caller's objects for those cameras are stale: their state
  lives in the workers (``fetch`` returns copies).  Use the serial or
  threaded loop where the pipelines' internals are read (the demo's
  annotated frames).
- Same outputs as the serial loop: the same code on the same frames, in the
  same order per camera; outputs in frame order.  An exception in a camera
  is raised to the caller once every worker has answered, like the threaded
  pool; the daemon turns it into FAULT.
- A worker that dies, or does not answer within ``timeout_s``, is an error
  too, and the pool stays failed: the workers are stopped and every later
  call raises, until the caller passes new pipelines (a new configuration),
  which start new workers.  A late answer is never taken for a later
  cycle's, and no worker resumes from the caller's stale copy of its state.

``workers <= 1`` or a single camera runs the serial loop in the caller.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections.abc import Mapping, Sequence
from multiprocessing import shared_memory

import numpy as np

from safetyd.perception.parallel import camera_jobs, process_serial
from safetyd.types import Frame, LinkState, PerceptionOutput

SLOTS = 3                  # frame slots per camera: this cycle's, the pipeline's previous one, one more


class ProcessPerception:
    """``process`` returns exactly what ``process_serial`` returns for the
    same pipelines and frames; the cameras are spread over ``workers``
    lanes (round robin, in the pipelines' order), lane 0 in this process."""

    def __init__(self, workers: int, timeout_s: float = 2.0, start_timeout_s: float = 120.0):
        self.workers = max(1, int(workers))
        self.timeout_s = float(timeout_s)        # a cycle's answer
        self.start_timeout_s = float(start_timeout_s)   # a new worker: interpreter, imports, pipelines
        self._key: tuple | None = None           # identities of the pipelines the workers hold
        self._failed: tuple[tuple, str] | None = None   # (key, why) of pipelines whose workers failed
        self._procs: list = []
        self._conns: list = []
        self._owner: dict[str, int] = {}         # worker camera -> worker index (lane - 1)
        self._local: list[str] = []              # the cameras processed in this process
        self._shm: dict[str, shared_memory.SharedMemory] = {}
        self._slots: dict[str, np.ndarray] = {}  # camera -> (SLOTS, H, W, 3) uint8 view of its shared memory
        self._next_slot: dict[str, int] = {}
        self._local_pipelines: dict[str, object] = {}

    def process(self, pipelines: Mapping[str, object], frames: Sequence[Frame],
                links: Sequence[LinkState]) -> list[PerceptionOutput]:
        jobs = camera_jobs(pipelines, frames)
        if self.workers <= 1 or len(pipelines) <= 1:
            return process_serial(pipelines, frames, links)
        self._start(pipelines)
        remote_links = tuple(LinkState(l.name, _floats(l.a), _floats(l.b), float(l.radius), _floats(l.va),
                                       _floats(l.vb)) for l in links)
        results: dict[int, PerceptionOutput] = {}
        first_error: tuple[int, BaseException] | None = None
        pending = {cam: list(idx) for cam, idx in jobs.items()}
        while any(pending.values()):
            # at most SLOTS - 1 frames of a camera per round, so no slot in use is overwritten
            batch: dict[int, list[tuple[str, list[int]]]] = {}
            local: list[tuple[str, list[int]]] = []
            for cam, idx in pending.items():
                if cam not in self._owner:
                    local.append((cam, idx))
                    pending[cam] = []
                    continue
                take, pending[cam] = idx[:SLOTS - 1], idx[SLOTS - 1:]
                if take:
                    batch.setdefault(self._owner[cam], []).append((cam, take))
            owed: set[int] = set()                       # workers sent frames and not yet heard from
            try:
                for w, items in batch.items():
                    owed.add(w)
                    self._send(w, ("frames", [(cam, [self._put(frames[i]) for i in take]) for cam, take in items],
                                   remote_links))
                answers = {cam: _run(pipelines[cam], [frames[i] for i in take], links) for cam, take in local}
                for w in batch:
                    answers.update(self._receive(w))
                    owed.discard(w)
            except BaseException:
                if owed and self._procs:                 # an answer still on its way would be read as the next one's
                    key = self._key
                    self.close(graceful=False)
                    self._failed = (key, "a cycle was interrupted while workers were busy")
                raise
            for cam, take in local + [it for items in batch.values() for it in items]:
                outs, err = answers[cam]
                results.update(zip(take, outs))
                if err is not None:
                    at = take[len(outs)]
                    if first_error is None or at < first_error[0]:
                        first_error = (at, err)
                    pending[cam] = []                 # as the serial loop: a camera stops at its error
        if first_error is not None:
            raise first_error[1]
        return [results[i] for i in sorted(results)]

    def prepare(self, pipelines: Mapping[str, object]) -> None:
        """Start the workers for these pipelines now (a worker takes ~1-2 s to
        start: an interpreter, the imports, the pipelines), not in the first
        cycle that needs them."""
        if self.workers > 1 and len(pipelines) > 1:
            self._start(pipelines)

    def fetch(self) -> dict[str, object]:
        """Copies of the pipelines as the workers hold them now (their models,
        patterns, last foreground), by camera name."""
        out: dict[str, object] = dict(self._local_pipelines)
        for w in range(len(self._conns)):
            self._send(w, ("fetch",))
            out.update(self._receive(w))
        return out

    # ------------------------------------------------------------------
    def _start(self, pipelines: Mapping[str, object]) -> None:
        key = tuple((name, id(p)) for name, p in pipelines.items())
        if self._failed is not None and self._failed[0] == key:
            raise RuntimeError(f"perception workers failed earlier ({self._failed[1]}); "
                               "new pipelines (a new configuration) start new ones")
        if key == self._key:
            return
        names = list(pipelines)
        lanes = min(self.workers, len(names))
        n = lanes - 1                            # worker processes
        if self._failed is None and len(self._procs) == n:
            self._free_frames()                  # new pipelines for the running workers (a reload): no restart
        else:
            self.close()
        self._failed = None
        self._key = key                          # (so that a failure while starting is remembered for it)
        try:
            self._assign(pipelines, names, lanes)
        except Exception as e:  # noqa: BLE001 - e.g. no shared memory left: the pool fails, the daemon FAULTs
            if self._failed is None:             # (_send and _receive have failed it already)
                self._fail(f"starting the perception workers: {type(e).__name__}: {e}")
            raise

    def _assign(self, pipelines: Mapping[str, object], names: list[str], lanes: int) -> None:
        """Lanes, frame slots and the workers' pipelines for a new set of pipelines."""
        n = lanes - 1
        self._local = names[0::lanes]
        self._local_pipelines = {name: pipelines[name] for name in self._local}
        remote = [name for name in names if name not in self._local_pipelines]
        if len(self._procs) < n:
            self._spawn(n)                       # first: it also starts the resource tracker, signals blocked
        for name in remote:
            cam = pipelines[name].camera
            shape = (SLOTS, cam.height, cam.width, 3)
            shm = shared_memory.SharedMemory(create=True, size=int(np.prod(shape)))
            self._shm[name] = shm
            self._slots[name] = np.ndarray(shape, np.uint8, buffer=shm.buf)
            self._next_slot[name] = 0
        for w in range(n):
            mine = names[w + 1::lanes]
            for name in mine:
                self._owner[name] = w
            self._send(w, ("init", {name: (pipelines[name], self._shm[name].name, self._slots[name].shape)
                                    for name in mine}))
        for w in range(n):
            self._receive(w, self.start_timeout_s)      # the worker holds its pipelines

    def _spawn(self, n: int) -> None:
        """Start worker processes up to ``n``.  They, and multiprocessing's
        resource tracker, start with SIGHUP and SIGINT blocked (a mask
        survives exec): those are the daemon's (reload, stop), and a signal
        sent to the whole process group, as a terminal's Ctrl-C or
        ``timeout`` forwarding one does, must not kill a worker under it."""
        from multiprocessing import resource_tracker
        ctx = mp.get_context("spawn")            # no fork of a process that may run threads
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGHUP, signal.SIGINT})
        try:
            resource_tracker.ensure_running()
            while len(self._procs) < n:
                w = len(self._procs)
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_worker, args=(child,), name=f"safetyd-perception-{w}", daemon=True)
                proc.start()
                child.close()
                self._procs.append(proc)
                self._conns.append(parent)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    def _put(self, f: Frame):
        """A frame as the worker reads it: (slot, seq, stamp), the image in the camera's next slot."""
        slots = self._slots[f.camera]
        img = f.image
        if not isinstance(img, np.ndarray) or img.shape != slots.shape[1:] or img.dtype != np.uint8:
            return (img, f.seq, f.stamp)         # the pipeline refuses it with its own message
        k = self._next_slot[f.camera]
        self._next_slot[f.camera] = (k + 1) % SLOTS
        np.copyto(slots[k], img)
        return (k, f.seq, f.stamp)

    def _send(self, w: int, msg) -> None:
        try:
            self._conns[w].send(msg)
        except (OSError, EOFError) as e:
            self._fail(f"perception worker {w} is gone: {e}")

    def _receive(self, w: int, timeout_s: float | None = None):
        conn = self._conns[w]
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        try:
            if not conn.poll(timeout_s):
                self._fail(f"perception worker {w} did not answer within {timeout_s:g} s")
            kind, payload = conn.recv()
        except (OSError, EOFError):
            self._fail(f"perception worker {w} died (exit code {self._procs[w].exitcode})")
        return payload

    def _fail(self, why: str):
        """Stop every worker, remember that these pipelines' workers failed, raise."""
        key = self._key
        self.close(graceful=False)
        self._failed = (key, why)
        raise RuntimeError(why)

    def close(self, graceful: bool = True) -> None:
        """Stop the workers (asked to exit, or at once) and free the shared memory."""
        for c in self._conns if graceful else ():
            try:
                c.send(None)
            except (OSError, EOFError):
                pass
        for p in self._procs:
            if graceful:
                p.join(timeout=5.0)
            if p.is_alive():
                p.terminate()
                p.join(timeout=1.0)
        for c in self._conns:
            c.close()
        self._procs, self._conns = [], []
        self._free_frames()

    def _free_frames(self) -> None:
        """Forget the pipelines' lanes and free their frame slots."""
        self._slots.clear()
        for shm in self._shm.values():
            try:
                shm.close()
            except BufferError:                  # a view still alive: the collector closes it
                pass
            try:
                shm.unlink()
            except FileNotFoundError:
                pass
        self._owner, self._shm, self._next_slot = {}, {}, {}
        self._local, self._local_pipelines = [], {}
        self._key = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


def _run(pipeline, frames: list[Frame], links) -> tuple[list[PerceptionOutput], BaseException | None]:
    """One camera's frames, oldest first; stops at the first exception and returns it."""
    outs = []
    try:
        for f in frames:
            outs.append(pipeline.process(f, links))
    except Exception as e:  # noqa: BLE001 - handed to the caller
        return outs, e
    return outs, None


def _floats(v) -> list[float]:
    return v.tolist() if isinstance(v, np.ndarray) else [float(c) for c in v]


def _worker(conn) -> None:
    """A worker: holds some cameras' pipelines and processes their frames."""
    import cv2
    cv2.setNumThreads(1)
    pipelines: dict = {}
    shms: list = []
    slots: dict[str, np.ndarray] = {}
    try:
        while True:
            msg = conn.recv()
            if msg is None:
                break
            if msg[0] == "init":                  # (again on a reload: the new pipelines replace the old)
                slots.clear()
                pipelines.clear()
                _close_all(shms)
                for name, (pipeline, shm_name, shape) in msg[1].items():
                    shm = shared_memory.SharedMemory(name=shm_name)
                    shms.append(shm)
                    slots[name] = np.ndarray(shape, np.uint8, buffer=shm.buf)
                    pipelines[name] = pipeline
                conn.send(("ok", None))
                continue
            if msg[0] == "fetch":
                conn.send(("ok", pipelines))
                continue
            _, work, links = msg
            answer = {cam: _run(pipelines[cam], [Frame(cam, seq, stamp, slots[cam][image] if isinstance(image, int)
                                                         else image) for image, seq, stamp in items], links)
                      for cam, items in work}
            try:
                conn.send(("ok", answer))
            except Exception:  # noqa: BLE001 - an exception that does not pickle: send its text
                conn.send(("ok", {cam: (o, None if e is None else RuntimeError(f"{type(e).__name__}: {e}"))
                                  for cam, (o, e) in answer.items()}))
    except (EOFError, OSError, KeyboardInterrupt):
        pass
    finally:
        slots.clear()
        pipelines.clear()
        _close_all(shms)


def _close_all(shms: list) -> None:
    """Detach from shared memory blocks (one still viewed by a live array is left to the collector)."""
    for shm in shms:
        try:
            shm.close()
        except BufferError:
            pass
    shms.clear()
