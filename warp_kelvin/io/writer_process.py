"""``WriterProcess``: a ``WriterUSD`` in a child process, so the simulation runs while USD writes.

pxr holds the GIL while it writes (``tools/pxr_gil_probe.py``), so a writer thread would not
overlap with the simulation's Python; a process does. The parent copies each frame's arrays (the
points, and the velocities, volume ratios and input pose where given) into one of a few slots of
shared memory and sends the slot's number; the child hands them to a ``WriterUSD`` made with the
same arguments, so it writes the very file the serial writer writes, and gives the slot back. The
slots take at most ``buffer_bytes`` (128 MiB: between 2 and 64 frames in flight), so memory stays
flat however long the bake, and the simulation runs on while the child starts (about half a
second: a Python, NumPy and pxr) unless the slots fill first. Where no shared memory can be had
(a file size limit, ``ulimit -f``, counts memory files too) the frames go through the connection.

The child writes only where it is told to (the bake's temporary file and clip folder); renaming
into place stays with the parent, after ``close`` has returned. It ignores SIGINT and SIGTERM (it
is in a process group of its own: a Ctrl-C reaches the parent only, which decides), dies with the
parent (``PR_SET_PDEATHSIG`` on Linux; everywhere, the end of its connection), and ``abort``
kills it and waits for it, which a bake does before it removes the temporary files on any failure.
An error in the child (a full disk, say) is sent back and raised in the parent at its next call,
as the same type with the same message; a child that dies without one is a ``ChildProcessError``.
"""

import contextlib
import json
import mmap
import os
import pickle
import queue
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import traceback
import weakref
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .writers import WriterUSD

if TYPE_CHECKING:
    from ..scene.meshes import MeshData
    from ..scene.scene import Scene

FIELDS = ("points", "velocities", "volume", "reference")  # what log_mesh passes on, in its order
ALIGN = 64
BUFFER_BYTES = 128 * 2**20  # the slots' shared memory, at most (but 2 slots at least)
MAX_SLOTS = 64
STOPPING = {signal.SIGINT, signal.SIGTERM}  # the parent's to act on: the child ignores them

# The child starts here: the package's facade (which imports Warp) is skipped; only the writer's
# modules, NumPy and pxr are imported.
_BOOT = """
import importlib.util, json, sys
sys.path[:0] = [p for p in json.loads(sys.argv[1]) if p not in sys.path]
spec = importlib.util.find_spec("warp_kelvin")
sys.modules["warp_kelvin"] = importlib.util.module_from_spec(spec)
from warp_kelvin.io.writer_process import child_main
child_main(*map(int, sys.argv[2:]))
"""


@dataclass
class _Settings:
    fps: float
    up_axis: str
    meters_per_unit: float


@dataclass
class _WriterScene:
    """What ``WriterUSD`` reads of a scene: its meshes (without their animation) and three settings."""

    meshes: list["MeshData"]
    settings: _Settings


def _writer_scene(scene: "Scene") -> _WriterScene:
    s = scene.settings
    meshes = [replace(m, animation=None, _triangles=m.triangles if m.has_normals else None) for m in scene.meshes]
    return _WriterScene(meshes, _Settings(float(s.fps), str(s.up_axis), float(s.meters_per_unit)))


def _anonymous_file() -> int:
    """A file descriptor of an anonymous file in memory (nothing to remove: it goes with its last user)."""
    if hasattr(os, "memfd_create"):
        return os.memfd_create("warp-kelvin-writer")
    handle = tempfile.TemporaryFile(dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
    fd = os.dup(handle.fileno())
    handle.close()
    return fd


def _kill(process: "subprocess.Popen[bytes]") -> None:
    if process.poll() is None:
        with contextlib.suppress(OSError):
            process.kill()
    with contextlib.suppress(Exception):
        process.wait()


class WriterProcess:
    """A ``WriterUSD`` in a child process (see the module's notes); the ``Writer`` protocol, plus ``abort``.

    Args:
        path, scene, frames, provenance, **options: as for ``WriterUSD`` (its keyword arguments).
        slots: frames in flight at most (each a copy of one frame's arrays in shared memory);
            default: as many as ``buffer_bytes`` hold, 2 to ``MAX_SLOTS``.
        buffer_bytes: the shared memory of the slots, at most (unless 2 slots need more).
    """

    def __init__(self, path: str | Path | None, scene: "Scene", *, frames: range, provenance: dict[str, Any],
                 slots: int | None = None, buffer_bytes: int = BUFFER_BYTES, **options: Any) -> None:
        if slots is not None and slots < 1:
            raise ValueError("slots must be at least 1")
        self._slots = slots
        self._buffer_bytes = buffer_bytes
        self._names = {m.name for m in scene.meshes}
        self._process: subprocess.Popen[bytes] | None = None
        self._conn: Connection | None = None
        self._buffer_fd = -1
        self._buffer: mmap.mmap | None = None
        self._layout: dict[tuple[str, str], tuple[int, tuple[int, ...], str]] | None = None
        self._slot_bytes = 0
        self._free: list[int] = []
        self._slot: int | None = None  # the current frame's slot
        self._frame: tuple[int, float] | None = None
        self._entries: list[tuple[str, dict[str, Any]]] = []
        self._first: list[tuple[str, dict[str, np.ndarray]]] = []  # the first frame, before the layout
        self.clip_layers: list[dict[str, Any]] = []
        spec = {"path": None if path is None else str(path), "scene": _writer_scene(scene), "frames": frames,
                "provenance": provenance, "options": options}
        spec_fd = child_end = -1
        try:
            spec_fd = _anonymous_file()
            data = memoryview(pickle.dumps(spec, protocol=pickle.HIGHEST_PROTOCOL))
            try:
                while data:
                    data = data[os.write(spec_fd, data):]
                os.lseek(spec_fd, 0, os.SEEK_SET)
            except OSError:  # a file size limit (ulimit -f) counts memory files too: sent on the connection
                os.close(spec_fd)
                spec_fd = -1
            self._buffer_fd = _anonymous_file()
            ours, theirs = socket.socketpair()
            self._conn = Connection(ours.detach())
            child_end = theirs.detach()
            held = signal.pthread_sigmask(signal.SIG_BLOCK, STOPPING)  # the child starts with them held
            try:
                self._process = subprocess.Popen(
                    [sys.executable, "-c", _BOOT, json.dumps(sys.path), str(child_end), str(spec_fd),
                     str(self._buffer_fd), str(os.getpid())],
                    pass_fds=tuple(fd for fd in (child_end, spec_fd, self._buffer_fd) if fd >= 0),
                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, process_group=0, close_fds=True)
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)
            self._finalizer = weakref.finalize(self, _kill, self._process)
            if spec_fd < 0:
                self._send(("spec", spec))  # waits for the child to start
        except BaseException:
            self.abort()
            raise
        finally:
            for fd in (spec_fd, child_end):
                if fd >= 0:
                    os.close(fd)

    @property
    def pid(self) -> int | None:
        """The child's process id (None once it is gone)."""
        return None if self._process is None else self._process.pid

    # -- the Writer protocol --------------------------------------------------------------------

    def begin_frame(self, frame: int, time: float) -> None:
        self._poll()
        self._frame = (frame, time)
        self._entries = []
        self._first = []
        self._slot = self._take_slot() if self._layout is not None else None

    def log_mesh(self, mesh: "MeshData | str", points: np.ndarray, *, velocities: np.ndarray | None = None,
                 volume: np.ndarray | None = None, reference: np.ndarray | None = None) -> None:
        name = mesh if isinstance(mesh, str) else mesh.name
        if name not in self._names:
            raise KeyError(name)
        given = {"points": points, "velocities": velocities, "volume": volume, "reference": reference}
        arrays = {k: np.asarray(v) for k, v in given.items() if v is not None}
        if self._layout is None:
            self._first.append((name, {k: np.array(a) for k, a in arrays.items()}))
            return
        self._entries.append((name, self._put(name, arrays)))

    def end_frame(self) -> None:
        assert self._frame is not None, "end_frame without begin_frame"
        if self._layout is None:
            self._allocate(self._first)
            self._slot = self._take_slot()
            self._entries = [(name, self._put(name, arrays)) for name, arrays in self._first]
            self._first = []
        self._send(("frame", self._slot, *self._frame, self._entries))
        self._frame, self._slot, self._entries = None, None, []

    def close(self) -> None:
        """Send the end, wait until the child has written and saved everything; raise its error if any."""
        self._send(("close",))
        while True:
            message = self._receive()
            if message[0] == "closed":
                self.clip_layers = message[1]
                break
        assert self._process is not None
        self._process.wait()
        self._release()

    def abort(self) -> None:
        """Kill the child and wait for it (it writes nothing more); idempotent."""
        if self._process is not None:
            _kill(self._process)
        self._release()

    # -- the parent's side ----------------------------------------------------------------------

    def _allocate(self, first: list[tuple[str, dict[str, np.ndarray]]]) -> None:
        """Lay the slots out for frames like ``first`` and tell the child."""
        layout: dict[tuple[str, str], tuple[int, tuple[int, ...], str]] = {}
        offset = 0
        for name, arrays in first:
            for key, a in arrays.items():
                layout[(name, key)] = (offset, a.shape, a.dtype.str)
                offset += -(-a.nbytes // ALIGN) * ALIGN
        self._slot_bytes = max(offset, ALIGN)
        slots = self._slots or max(2, min(MAX_SLOTS, self._buffer_bytes // self._slot_bytes))
        size = self._slot_bytes * slots
        try:
            os.ftruncate(self._buffer_fd, size)
            self._buffer = mmap.mmap(self._buffer_fd, size)
        except OSError:  # no room for it (a file size limit counts memory files too): the frames go on the connection
            layout, size = {}, 0
        self._layout = layout
        self._free = list(range(slots))
        self._send(("layout", size, layout, self._slot_bytes))

    def _put(self, name: str, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        """Copy ``arrays`` into the current slot: {field: "slot"}, or the array itself where the slot
        has no room of its shape and type, or there are no slots (sent with the message)."""
        assert self._layout is not None and self._slot is not None
        out: dict[str, Any] = {}
        for key, a in arrays.items():
            entry = self._layout.get((name, key))
            if entry is None or entry[1] != a.shape or entry[2] != a.dtype.str or self._buffer is None:
                out[key] = np.array(a)
                continue
            offset, shape, dtype = entry
            view = np.ndarray(shape, dtype, buffer=self._buffer, offset=self._slot * self._slot_bytes + offset)
            np.copyto(view, a)
            del view
            out[key] = "slot"
        return out

    def _take_slot(self) -> int:
        while not self._free:
            self._receive()
        return self._free.pop(0)

    def _poll(self) -> None:
        """Take in what the child sent so far (slots given back; an error is raised)."""
        while self._conn is not None and self._conn.poll():
            self._receive()

    def _send(self, message: tuple[Any, ...]) -> None:
        if self._conn is None:
            raise ChildProcessError("the USD writer process was stopped")
        try:
            self._conn.send(message)
        except OSError:  # it ended: its error, if it sent one, is waiting
            while True:
                self._receive()

    def _receive(self) -> tuple[Any, ...]:
        """The child's next message; a slot given back is put back in the free list. Its error is
        raised here (the child killed first), as is its end without one."""
        if self._conn is None:
            raise ChildProcessError("the USD writer process was stopped")
        try:
            message = self._conn.recv()
        except (EOFError, OSError):
            assert self._process is not None
            pid = self._process.pid
            _kill(self._process)
            code = self._process.returncode
            self._release()
            how = (f"killed by {signal.Signals(-code).name}" if code is not None and code < 0
                   else f"exit status {code}")
            raise ChildProcessError(f"the USD writer process (pid {pid}) ended unexpectedly ({how})") from None
        if message[0] == "free":
            self._free.append(message[1])
        elif message[0] == "error":
            err = pickle.loads(message[1])
            child = self.pid
            self.abort()
            err.add_note(f"(raised in the USD writer process, pid {child})\n{message[2]}")
            raise err
        return tuple(message)

    def _release(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._buffer is not None:
            with contextlib.suppress(BufferError):
                self._buffer.close()
            self._buffer = None
        if self._buffer_fd >= 0:
            os.close(self._buffer_fd)
            self._buffer_fd = -1
        self._free = []


# -- the child's side -------------------------------------------------------------------------------


class _HashingWriter(WriterUSD):
    """``WriterUSD`` whose ``samples_sha256`` digests are updated on a thread of their own, in the
    writer's order (hashlib lets go of the GIL; pxr, which holds it, writes meanwhile). The digests
    are read once the thread has caught up: at the end of each clip layer and at ``close``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)  # the rest points are hashed here, first
        self._pending: queue.Queue[tuple[Any, Any, memoryview] | None] = queue.Queue(maxsize=16)
        self._hasher = threading.Thread(target=self._hash_all, name="samples_sha256", daemon=True)
        self._hasher.start()

    def _hash_all(self) -> None:
        while True:
            item = self._pending.get()
            if item is not None:
                digest, clip_digest, data = item
                digest.update(data)
                if clip_digest is not None:
                    clip_digest.update(data)
            self._pending.task_done()
            if item is None:
                return

    def _hash(self, data: memoryview) -> None:
        self._pending.put((self._digest, self._clip_digest, data))

    def _end_clip(self) -> None:
        self._pending.join()
        super()._end_clip()

    def close(self) -> None:
        self._pending.join()
        self._pending.put(None)
        self._hasher.join()
        super().close()


def _portable(err: BaseException) -> bytes:
    """``err`` pickled so that it unpickles as the same type with the same message: itself, or its
    type made again from the text of its arguments (pxr's ``Tf.ErrorException`` holds ``Tf.Error``
    objects, which do not pickle), or else a RuntimeError with its type and message."""
    text = str(err)
    for make in (lambda: err, lambda: type(err)(*map(str, err.args)), lambda: type(err)(text)):
        try:
            data = pickle.dumps(make())
            again = pickle.loads(data)
        except Exception:
            continue
        if type(again) is type(err) and str(again) == text:
            return data
    return pickle.dumps(RuntimeError(f"{type(err).__module__}.{type(err).__qualname__}: {text}"))


def _die_with_parent(parent: int) -> None:
    """Be killed when the parent dies (Linux); exit now if it is gone already."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:
        os._exit(0)


def child_main(conn_fd: int, spec_fd: int, buffer_fd: int, parent: int) -> None:
    """The writer process: make the ``WriterUSD``, write every frame the parent sends, close it."""
    for signum in STOPPING:
        signal.signal(signum, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOPPING)  # held since its start: any that came are dropped
    _die_with_parent(parent)
    conn = Connection(conn_fd)
    try:
        if spec_fd >= 0:
            with os.fdopen(spec_fd, "rb") as f:
                spec = pickle.loads(f.read())
        else:
            _, spec = conn.recv()
        writer = _HashingWriter(spec["path"], spec["scene"], frames=spec["frames"], provenance=spec["provenance"],
                           **spec["options"])
        meshes = {m.name: m for m in spec["scene"].meshes}
        buffer: mmap.mmap | None = None
        layout: dict[tuple[str, str], tuple[int, tuple[int, ...], str]] = {}
        slot_bytes = 0
        while True:
            message = conn.recv()
            if message[0] == "layout":
                _, size, layout, slot_bytes = message
                buffer = mmap.mmap(buffer_fd, size) if size else None
            elif message[0] == "frame":
                _, slot, frame, time, entries = message
                writer.begin_frame(frame, time)
                for name, fields in entries:
                    arrays = {}
                    for key, value in fields.items():
                        if isinstance(value, str):
                            offset, shape, dtype = layout[(name, key)]
                            value = np.ndarray(shape, dtype, buffer=buffer, offset=slot * slot_bytes + offset)
                        arrays[key] = value
                    points = arrays.pop("points")
                    velocities = arrays.pop("velocities", None)
                    writer.log_mesh(meshes[name], points, velocities=velocities, **arrays)
                    del arrays, points, velocities, value
                writer.end_frame()
                conn.send(("free", slot))
            elif message[0] == "close":
                writer.close()
                conn.send(("closed", writer.clip_layers))
                return
    except EOFError:  # the parent is gone, or gave up on this bake
        return
    except BaseException as err:
        with contextlib.suppress(OSError):
            conn.send(("error", _portable(err), traceback.format_exc()))
        sys.exit(1)
