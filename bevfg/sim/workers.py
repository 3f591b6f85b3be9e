"""Albedo of a frame's hit points in helper processes beside the calling thread.

The shading is thousands of short numpy calls. Threads running them side by side spend more
time handing the GIL to each other than they gain: on this project's 2-core machine, two
shading threads rendered no faster than one. Helper processes share no GIL. Each one holds
its own :class:`~bevfg.sim.materials.Materials` of the same world, and the frame's points and
their albedo live in shared memory. The calling thread and the helpers take chunks of the
(material-grouped) points from a shared counter until none is left, big chunks first, so the
split follows whatever each of them gets done. Every point's albedo depends only on its own
inputs, so the values do not depend on the split or on the number of helpers.

Helpers are started with ``spawn`` (forking a process that already runs Open3D/TBB threads is
unsafe) and stopped by :meth:`AlbedoWorkers.close`, when the owner is garbage collected, or at
interpreter exit (they are daemons and also leave when their pipe closes). They ignore SIGINT:
Ctrl-C reaches the whole process group, and the renderer's process, not each helper, answers it
(a helper interrupted mid-wait would print its own traceback).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import threading
import time
import traceback
import weakref

import numpy as np

from bevfg.sim.config import SimConfig
from bevfg.sim.materials import Materials
from bevfg.sim.rows import tune_malloc
from bevfg.sim.scene import Scene, build_scene
from bevfg.sim.world import World

# shared arrays: name -> (dtype, columns); the inputs of Materials.albedo and its output
_FIELDS = {
    "x": (np.float32, 1),
    "y": (np.float32, 1),
    "z": (np.float32, 1),
    "n": (np.float32, 3),
    "fp": (np.float32, 1),
    "mat": (np.uint8, 1),
    "obj": (np.int32, 1),
    "albedo": (np.float32, 3),
}
_INPUTS = ("x", "y", "z", "n", "fp", "mat", "obj")
_MIN_CHUNK = 8192  # points; smaller chunks cost more in per-call overhead than they balance
_REPLY_TIMEOUT_S = 300.0  # a helper that has not answered by then is taken as hung
_MIN_SHARED_HITS = 16384  # frames with fewer hit points compute all albedo in the calling thread


def cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def start_helpers(width: int, height: int, nthreads: int = 0) -> AlbedoWorkers | None:
    """Start the albedo helper processes of a ``width`` x ``height`` renderer of ``nthreads``
    cores now, before its world exists (their start-up then overlaps the world's construction).

    Returns None where the renderer would use none (one core, a tiny image) or they cannot start
    here (the renderer then tries again at its first frame and says why it shades in one thread).
    """
    helpers = (int(nthreads) or cores()) - 1
    if helpers < 1 or width * height < _MIN_SHARED_HITS:
        return None
    try:
        return AlbedoWorkers(None, helpers, width * height)
    except (OSError, AssertionError):  # e.g. in a daemonic process, which may not have children
        return None


def _views(raw: dict, capacity: int) -> dict[str, np.ndarray]:
    """numpy views (capacity,) or (capacity, columns) of the shared buffers."""
    out = {}
    for name, (dtype, cols) in _FIELDS.items():
        a = np.frombuffer(raw[name], dtype=dtype, count=capacity * cols)
        out[name] = a.reshape(capacity, cols) if cols > 1 else a
    return out


def chunk_bounds(m: int, workers: int) -> list[int]:
    """Boundaries of chunks of m points for ``workers`` takers: each chunk 1 / (2 workers) of what is
    left, at least ``_MIN_CHUNK`` points, so the last chunks (the ones that decide who waits) are small."""
    bounds = [0]
    while bounds[-1] < m:
        rest = m - bounds[-1]
        bounds.append(min(m, bounds[-1] + max(_MIN_CHUNK, rest // (2 * workers))))
    return bounds


def _shade_chunks(materials: Materials, v: dict[str, np.ndarray], bounds: list[int], counter) -> None:
    """Albedo of the chunks [bounds[i], bounds[i + 1]) claimed from ``counter`` until none is left."""
    while True:
        with counter.get_lock():
            i = counter.value
            counter.value = i + 1
        if i >= len(bounds) - 1:
            return
        s = slice(bounds[i], bounds[i + 1])
        materials.albedo(*(v[name][s] for name in _INPUTS), out=v["albedo"][s])


def _serve(conn, raw: dict, capacity: int, counter) -> None:
    """Helper process: receive the world, then answer each list of chunk bounds with ("done", CPU
    seconds) or ("error", traceback)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the renderer's to handle; it stops us
    tune_malloc()
    try:
        world = conn.recv()
        if isinstance(world, tuple):  # ("build", cfg, seed): build the scene, send it, keep its world
            try:
                scene = build_scene(*world[1:])
            except Exception:
                conn.send(("error", traceback.format_exc()))
                return
            conn.send(("scene", scene, time.process_time()))
            world = scene.world
    except (EOFError, OSError):
        return
    if world is None:
        return
    materials = Materials(world)
    v = _views(raw, capacity)
    while True:
        try:
            bounds = conn.recv()
        except EOFError:  # the renderer's process is gone
            return
        if bounds is None:
            return
        try:
            _shade_chunks(materials, v, bounds, counter)
            reply = ("done", time.process_time())
        except Exception:
            reply = ("error", traceback.format_exc())
        try:
            conn.send(reply)
        except OSError:  # the renderer's end is closed (it stopped, e.g. on Ctrl-C): nobody to answer
            return


@contextlib.contextmanager
def _sigint_blocked():
    """Block SIGINT in this thread meanwhile (a Ctrl-C waits, it is not lost).

    A process started meanwhile inherits the blocked signal, so a helper that is still starting
    up, before :func:`_serve` ignores SIGINT, is not interrupted either.
    """
    if not hasattr(signal, "pthread_sigmask"):  # Windows: no signal masks
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _stop(procs: list, conns: list, senders: list) -> None:
    for t in senders:  # a world still being sent goes first: one writer per pipe at a time
        t.join(timeout=30)
    for conn in conns:
        try:
            conn.send(None)
            conn.close()
        except OSError:
            pass
    for p in procs:
        p.join(timeout=5)
        if p.is_alive():
            p.terminate()


class AlbedoWorkers:
    """``helpers`` processes that compute albedo beside the calling thread.

    Usage per frame: fill ``inputs[name][:m]`` (the arguments of :meth:`Materials.albedo`),
    then :meth:`albedo` returns the (m, 3) result (a view of shared memory, valid until the
    next call).

    The processes start at once and the scene follows when known (``world`` here, or
    :meth:`set_world`), sent by a background thread: a simulation starts its helpers before it
    builds the world, so their start-up (a fresh interpreter and its imports, about a second)
    overlaps that single-threaded work instead of delaying the first frame. Or the first helper
    builds the scene itself (:meth:`request_scene`, then :meth:`scene` returns it), while the
    caller imports Open3D.

    Args:
        world: the scene, sent once to every helper (None: later, by :meth:`set_world`).
        helpers: number of helper processes (>= 1).
        capacity: most points per frame.
    """

    def __init__(self, world: World | None, helpers: int, capacity: int):
        if helpers < 1:
            raise ValueError(f"helpers must be >= 1, got {helpers}")
        ctx = mp.get_context("spawn")
        raw = {name: ctx.RawArray("b", capacity * cols * np.dtype(dt).itemsize) for name, (dt, cols) in _FIELDS.items()}
        self._counter = ctx.Value("q", 0)
        self._views = _views(raw, capacity)
        self.inputs = {name: self._views[name] for name in _INPUTS}
        self.capacity = capacity
        self._conns, self._procs = [], []
        self._sender: threading.Thread | None = None
        self._senders: list[threading.Thread] = []  # the sender, for _stop
        self._send_error: BaseException | None = None
        self._finalizer = weakref.finalize(self, _stop, self._procs, self._conns, self._senders)
        for k in range(helpers):
            parent, child = ctx.Pipe()
            p = ctx.Process(
                target=_serve, args=(child, raw, capacity, self._counter), name=f"bevfg-albedo-{k}", daemon=True
            )
            with _sigint_blocked():
                p.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(p)
        self._cpu_s = [0.0] * helpers
        self._has_world = [False] * helpers
        self._building = False  # helper 0 was asked to build the scene and has not answered yet
        self._build_lost = False  # that request never reached it
        if world is not None:
            self.set_world(world)

    def request_scene(self, cfg: SimConfig, seed: int) -> None:
        """Ask the first helper to build the scene of ``cfg`` and ``seed`` (:func:`~bevfg.sim.scene.build_scene`)
        and keep its world; :meth:`scene` returns it. The caller meanwhile does other work."""
        if self._sender is not None or self._building or self._has_world[0]:
            raise RuntimeError("the helpers already have their world")
        self._building = True
        try:
            self._conns[0].send(("build", cfg, seed))
        except OSError:  # the helper is gone: scene() says so
            self._build_lost = True

    def scene(self) -> Scene | None:
        """The scene asked for by :meth:`request_scene`; None where the helper failed to build or
        send it (the caller builds it itself then: the same code, the same bytes)."""
        if not self._building:
            raise RuntimeError("no scene was requested")
        self._building = False
        conn = self._conns[0]
        if self._build_lost:
            return None
        try:
            if not conn.poll(_REPLY_TIMEOUT_S):
                return None
            reply = conn.recv()
        except (EOFError, OSError):
            return None
        if reply[0] != "scene":
            return None
        self._has_world[0] = True
        self._cpu_s[0] = reply[2]
        return reply[1]

    def set_world(self, world: World) -> None:
        """Send the scene to every helper that lacks it, in a background thread (:meth:`albedo` waits for it)."""
        if self._sender is not None or self._building:
            raise RuntimeError("the helpers already have their world")
        conns = [c for c, has in zip(self._conns, self._has_world, strict=True) if not has]

        def send() -> None:
            try:
                for conn in conns:
                    conn.send(world)
            except BaseException as e:  # raised by the next albedo() call, in the caller's thread
                self._send_error = e

        self._sender = threading.Thread(target=send, name="bevfg-albedo-world", daemon=True)
        self._senders.append(self._sender)
        self._sender.start()

    def _world_sent(self) -> None:
        if self._sender is None:
            raise RuntimeError("albedo helpers have no world: call set_world first")
        self._sender.join()
        if self._send_error is not None:
            raise OSError(f"sending the world to the albedo helpers failed: {self._send_error}")

    @property
    def helpers(self) -> int:
        return len(self._procs)

    @property
    def cpu_s(self) -> float:
        """CPU seconds the helpers have used so far (as of their last answers)."""
        return float(sum(self._cpu_s))

    def albedo(self, materials: Materials, m: int) -> np.ndarray:
        """Albedo (m, 3) of the first m points of :attr:`inputs`, shared between this thread and the helpers."""
        if not 0 <= m <= self.capacity:
            raise ValueError(f"{m} points exceed the capacity {self.capacity}")
        self._world_sent()
        bounds = chunk_bounds(m, self.helpers + 1)
        self._counter.value = 0
        for conn in self._conns:
            conn.send(bounds)
        try:
            _shade_chunks(materials, self._views, bounds, self._counter)
        finally:  # every helper finishes its chunk before the buffers are refilled
            errors = [self._reply(k) for k in range(self.helpers)]
        errors = [e for e in errors if e]
        if errors:
            raise RuntimeError("albedo helper process failed:\n" + errors[0])
        return self._views["albedo"][:m]

    def _reply(self, k: int) -> str | None:
        """Wait for helper k's answer; its traceback on failure."""
        conn, p = self._conns[k], self._procs[k]
        try:
            if not conn.poll(_REPLY_TIMEOUT_S):
                raise RuntimeError(f"albedo helper {p.name} did not answer within {_REPLY_TIMEOUT_S:.0f} s")
            status, value = conn.recv()
        except (EOFError, OSError):
            raise RuntimeError(f"albedo helper {p.name} died (exit code {p.exitcode})") from None
        if status == "done":
            self._cpu_s[k] = value
            return None
        return value

    def close(self) -> None:
        """Stop the helpers (also done when this object is garbage collected)."""
        self._finalizer()
