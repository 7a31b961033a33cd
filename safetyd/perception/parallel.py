"""Cameras processed in parallel: one cycle's frames over a pool of threads.

Each camera's ``CameraPerception`` owns all of its state (model, patterns,
previous frame) and shares nothing mutable with the others, so the cameras
of one cycle are independent: processing them at the same time gives the
same outputs as one after the other.  The heavy work of a frame is OpenCV
(classification, morphology, contours, remaps), which releases the GIL, so
threads use the machine's cores without copying frames to other processes;
the Python glue between the OpenCV calls does hold the GIL, which is what
limits the speed-up (docs/performance.md has the measured figures).

Order and determinism:

- the frames of one camera are processed in their order, by one task (a
  camera with two frames in one cycle sees them oldest first, as in the
  serial loop);
- the outputs are returned in the order of the frames, whatever order the
  threads finish in;
- a frame of a camera without a pipeline is skipped, as in the serial loop;
- an exception in any camera is raised to the caller (the daemon turns it
  into FAULT) once every task of the cycle has finished, so no thread is
  still writing into a pipeline when the caller goes on.  The first failing
  camera in frame order is the one raised.  (Unlike the serial loop, the
  cameras after it have been processed too; the FAULT latches either way.)

``workers <= 1`` (or a single camera) runs the serial loop in the caller's
thread: no pool is created.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor

from safetyd.types import Frame, LinkState, PerceptionOutput


def process_serial(pipelines: Mapping[str, object], frames: Sequence[Frame],
                   links: Sequence[LinkState]) -> list[PerceptionOutput]:
    """The reference loop: every frame whose camera has a pipeline, in order."""
    out = []
    for f in frames:
        p = pipelines.get(f.camera)
        if p is not None:
            out.append(p.process(f, links))
    return out


def camera_jobs(pipelines: Mapping[str, object], frames: Sequence[Frame]) -> dict[str, list[int]]:
    """The indices of each camera's frames, in frame order (cameras without a pipeline left out)."""
    jobs: dict[str, list[int]] = {}
    for i, f in enumerate(frames):
        if f.camera in pipelines:
            jobs.setdefault(f.camera, []).append(i)
    return jobs


class ParallelPerception:
    """Runs ``CameraPerception.process`` for the cameras of one cycle on
    ``workers`` threads.  ``process`` returns exactly what
    ``process_serial`` returns for the same pipelines and frames."""

    def __init__(self, workers: int):
        self.workers = max(1, int(workers))
        self._pool: ThreadPoolExecutor | None = None

    def _executor(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="perception")
        return self._pool

    def process(self, pipelines: Mapping[str, object], frames: Sequence[Frame],
                links: Sequence[LinkState]) -> list[PerceptionOutput]:
        jobs = camera_jobs(pipelines, frames)
        if self.workers <= 1 or len(jobs) <= 1:
            return process_serial(pipelines, frames, links)
        pool = self._executor()
        futures: dict[str, Future] = {
            cam: pool.submit(_run_camera, pipelines[cam], [frames[i] for i in idx], links)
            for cam, idx in jobs.items()}
        results: dict[int, PerceptionOutput] = {}
        first_error: tuple[int, BaseException] | None = None
        for cam, fut in futures.items():                   # wait for all of them, errors or not
            outs, err = fut.result()
            idx = jobs[cam]
            for i, o in zip(idx, outs):
                results[i] = o
            if err is not None:
                at = idx[len(outs)]
                if first_error is None or at < first_error[0]:
                    first_error = (at, err)
        if first_error is not None:
            raise first_error[1]
        return [results[i] for i in sorted(results)]

    def prepare(self, pipelines: Mapping[str, object]) -> None:
        """Nothing to start ahead: threads start with the first cycle in microseconds."""

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __del__(self):
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.shutdown(wait=False)


def _run_camera(pipeline, frames: list[Frame], links) -> tuple[list[PerceptionOutput], BaseException | None]:
    """One camera's frames, oldest first; stops at the first exception and returns it."""
    outs = []
    try:
        for f in frames:
            outs.append(pipeline.process(f, links))
    except BaseException as e:  # noqa: BLE001 - handed to the caller's thread
        return outs, e
    return outs, None
