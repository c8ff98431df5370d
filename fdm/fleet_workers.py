"""A :class:`fdm.jsbsim_fleet.JsbsimFleet` whose JSBSim instances fly in worker processes.

Each aircraft's JSBSim is independent of every other's, so a fleet can be split across
processes without changing a bit of what it flies. :class:`WorkerFleet` keeps the
fleet's bookkeeping in the calling process (the parked columns, the state block, the
course and turn rates, everything :class:`JsbsimFleet` computes from the property
reads) and moves only the JSBSim instances out: worker ``w`` of ``W`` holds a
:class:`JsbsimFleet` of all N aircraft in which it flies aircraft ``i`` with
``i % W == w`` (the others are parked there, without an instance), so its aircraft
are created, trimmed, seeded (turbulence seed ``seed + i``) and stepped exactly as in a
single-process fleet.

Lockstep. Per guidance step the parent writes the bank commands into shared memory
and sends each worker one small message (the number of FDM steps); each worker writes
its commands into its aircraft, runs the FDM steps, writes its aircraft's property
reads (``fdm.kernels.READ_PROPERTIES`` and the yaw) into shared memory and answers
with one byte. The parent then builds the (9, N) state block from those reads with
the same compiled kernel (``fdm.kernels.fleet_read``) and the same numpy arctangent
as the single-process fleet: the doubles are the same, and so is every log column,
whatever the number of workers (tests/test_fleet_workers.py). Nothing is pickled per
tick; launches, parking, altitude offsets and modes (rare) go as pickled messages.
Pipes were measured against ``multiprocessing.Barrier`` for the per-tick wake-up:
about 60 us against 130 us a round with two workers on the 2-core test machine.

Lifetime. The workers ignore SIGINT and SIGTERM (the parent decides when a run ends
and stops them in :meth:`WorkerFleet.close`), ask the kernel to kill them when the
parent dies (Linux ``PR_SET_PDEATHSIG``) and exit when their pipe to the parent
closes; a finaliser stops them if the fleet is dropped unclosed. A worker that dies
ends the run with :class:`WorkerDied`, naming the worker, its pid, how it ended and
the aircraft it flew.

The per-aircraft ``FGFDMExec`` instances and flight controllers are not reachable from
the parent (:attr:`WorkerFleet.fdms` and :attr:`WorkerFleet.controllers` say so): the
MAVLink vehicle and SITL, which need them, stay single-process.
"""

from __future__ import annotations

import ctypes
import inspect
import mmap
import os
import pickle
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import weakref
from multiprocessing.connection import Connection

import numpy as np

from fdm.flight_controller import FlightMode
from fdm.jsbsim_fleet import JsbsimFleet

RAW_COLS = 8  # per aircraft: the 7 READ_PROPERTIES, then attitude/psi-rad

_STEP, _CALL = b"S", b"C"
_OK, _ERR = b"K", b"E"
_STEP_FMT = "<iB"  # FDM steps, "commanded since the last step"
_PR_SET_PDEATHSIG = 1


class WorkerDied(RuntimeError):
    """A worker process ended while the fleet still needed it."""


def default_workers() -> int:
    """One worker per core this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


# ------------------------------------------------------------------ worker side
def _die_with_parent(parent_pid: int) -> None:
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:  # the parent died before the request took hold
        os._exit(1)


def _write_reads(fleet: JsbsimFleet, raw: np.ndarray) -> None:
    fly = fleet._flying_idx
    if fly.size:
        raw[fly, :RAW_COLS - 1] = fleet._raw_reads().reshape(fly.size, RAW_COLS - 1)
        raw[fly, RAW_COLS - 1] = fleet._psi()


def _call(fleet: JsbsimFleet, op: str, args: tuple) -> None:
    if op == "launch":
        ids, park_pos, park_course, alt_sp, airspeed_sp, bank_cmd = args
        fleet._park_pos[ids] = park_pos
        fleet._park_course[ids] = park_course
        fleet._alt_sp[ids] = alt_sp
        fleet._airspeed_sp[ids] = airspeed_sp
        bank = np.array(fleet._bank_cmd, dtype=float)
        bank[ids] = bank_cmd
        fleet._bank_cmd = bank
        fleet._fill_parked(ids)
        fleet.launch(ids)
    elif op == "park":
        ids, pos, course = args
        fleet.park(ids, pos, course)
    elif op == "altitude":
        fleet.set_altitude_offsets(args[0])
    elif op == "mode":
        mode, ids = args
        fleet.set_mode(FlightMode(mode), ids)
    else:
        raise ValueError(f"unknown worker call {op!r}")


def _worker_main(fd: int) -> None:
    """A worker's life: build its share of the fleet, then answer the parent until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent ends the run, then the workers
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    conn = Connection(fd)
    parent_pid, shm_path, n, wid, n_workers, kwargs = pickle.loads(conn.recv_bytes())
    _die_with_parent(parent_pid)
    with open(shm_path, "r+b") as f:
        shm = mmap.mmap(f.fileno(), 8 * n * (1 + RAW_COLS))
    try:
        cmd = np.ndarray((n,), dtype=float, buffer=shm)
        raw = np.ndarray((n, RAW_COLS), dtype=float, buffer=shm, offset=cmd.nbytes)
        mine = np.arange(n) % n_workers == wid
        parked = kwargs.pop("parked")
        parked = np.zeros(n, bool) if parked is None else np.broadcast_to(np.asarray(parked, bool), (n,))
        try:
            fleet = JsbsimFleet(**kwargs, parked=parked | ~mine)
            _write_reads(fleet, raw)
        except Exception as exc:  # noqa: BLE001 - handed to the parent, which raises it
            conn.send_bytes(_ERR + pickle.dumps((type(exc).__name__, str(exc))))
            return
        conn.send_bytes(_OK)
        step_size = struct.calcsize(_STEP_FMT)
        while True:
            try:
                msg = conn.recv_bytes()
            except (EOFError, OSError):
                return  # the parent is gone
            try:
                if msg[:1] == _STEP and len(msg) == 1 + step_size:
                    n_sub, commanded = struct.unpack_from(_STEP_FMT, msg, 1)
                    if commanded:
                        fleet.command(cmd)
                    fleet._advance(n_sub)
                    fleet._ctrl_phase = (fleet._ctrl_phase + n_sub) % fleet._ctrl_every
                    _write_reads(fleet, raw)
                    conn.send_bytes(_OK)
                    continue
                op, args = pickle.loads(msg[1:])
                if op == "quit":
                    # straight out: freeing the JSBSim instances one by one and tearing down the
                    # interpreter (numba, numpy) took 0.4 s of a 100-aircraft run's wall clock,
                    # which the parent waits for; the kernel frees it all at once, and a
                    # worker has no file of its own to flush
                    conn.send_bytes(_OK)
                    sys.stdout.flush()
                    sys.stderr.flush()
                    os._exit(0)
                _call(fleet, op, args)
                _write_reads(fleet, raw)
                conn.send_bytes(_OK)
            except Exception as exc:  # noqa: BLE001 - handed to the parent, which raises it
                conn.send_bytes(_ERR + pickle.dumps((type(exc).__name__, str(exc))))
    finally:
        del cmd, raw
        shm.close()


# ------------------------------------------------------------------ parent side
def _shutdown(procs: list, conns: list, shm_path: list) -> None:
    """Stop the workers (politely, then by force) and remove the shared file if still there."""
    for c in conns:
        try:
            c.send_bytes(_CALL + pickle.dumps(("quit", ())))
        except (OSError, ValueError):
            pass
    for p in procs:
        try:
            p.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5.0)
    for c in conns:
        c.close()
    procs.clear()
    conns.clear()
    _unlink(shm_path)


def _unlink(shm_path: list) -> None:
    while shm_path:
        try:
            os.unlink(shm_path.pop())
        except FileNotFoundError:
            pass


def _shared_dir() -> str | None:
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None


class WorkerFleet(JsbsimFleet):
    """:class:`JsbsimFleet`'s parameters and behaviour, its aircraft flown by ``workers``
    processes (at most one per aircraft; see the module's text)."""

    overlaps_step = True  # begin_step starts the step in the workers: the caller's work overlaps it

    def __init__(self, *args, workers: int, **kwargs) -> None:
        if int(workers) < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        bound = inspect.signature(JsbsimFleet.__init__).bind(self, *args, **kwargs)
        bound.apply_defaults()
        self._fleet_kwargs = {k: v for k, v in bound.arguments.items() if k != "self"}
        self._workers_wanted = int(workers)
        self._procs: list = []
        self._conns: list = []
        self._shm = None
        self._shm_path: list = []  # the shared file until every worker has mapped it
        self._finalizer = None
        self._commanded = False
        self._in_flight: int | None = None  # FDM steps begun by begin_step, not yet collected
        self._psi_seen = None  # the yaws of the last collected step (the shared block is rewritten by the next)
        try:
            super().__init__(*args, **kwargs)
        except BaseException:
            self.close()
            raise

    @property
    def workers(self) -> int:
        """The number of worker processes."""
        return self._n_workers

    @property
    def worker_pids(self) -> list[int]:
        """The worker processes' ids, worker 0 first."""
        return [p.pid for p in self._procs]

    @property
    def controllers(self) -> list:
        raise AttributeError("WorkerFleet: the flight controllers live in the worker processes "
                             "(use a JsbsimFleet, one process, to reach them)")

    @property
    def fdms(self) -> list:
        raise AttributeError("WorkerFleet: the FGFDMExec instances live in the worker processes "
                             "(use a JsbsimFleet, one process, to reach them)")

    def command(self, values) -> None:
        if self._in_flight is not None:
            raise RuntimeError("WorkerFleet.command: a step begun by begin_step must be finished by step() first")
        v = np.array(values, dtype=float).reshape(-1)
        if v.shape[0] != self._n:
            raise ValueError(f"expected {self._n} bank commands, got {v.shape[0]}")
        self._bank_cmd = v
        self._cmd[:] = v  # the workers write them into their aircraft at the next step
        self._commanded = True

    def set_mode(self, mode: FlightMode, index=None) -> None:
        idx = np.flatnonzero(self._flying) if index is None else ([index] if isinstance(index, int) else index)
        idx = [int(i) for i in idx]
        for i in idx:
            if not self._flying[i]:
                raise ValueError(f"aircraft {i} is parked; launch it first")
        ids = np.asarray(idx, dtype=np.int64)
        self._ask({w: ("mode", (FlightMode(mode).value, ids[self._owner[ids] == w].tolist()))
                   for w in range(self._n_workers)})

    def close(self) -> None:
        if getattr(self, "_finalizer", None) is not None:
            self._finalizer()  # _shutdown, once
            self._finalizer = None
        elif getattr(self, "_procs", None) or getattr(self, "_shm_path", None):
            _shutdown(self._procs, self._conns, self._shm_path)
        self._cmd = self._raw = None
        if getattr(self, "_shm", None) is not None:
            try:
                self._shm.close()
            except BufferError:  # an array on it is still held somewhere: the mapping goes with it
                pass
        super().close()

    # ------------------------------------------------------------ the hooks
    def _start(self, i: int, pos_m, course_rad: float) -> None:
        """Nothing here: the workers start their own aircraft when they are spawned."""

    def _spawn(self) -> None:
        n = self._n
        w_count = min(self._workers_wanted, n)
        self._n_workers = w_count
        self._owner = np.arange(n) % w_count
        size = 8 * n * (1 + RAW_COLS)
        # a file in memory (/dev/shm) both sides map; removed once every worker has mapped
        # it, so that nothing is left behind however the processes end
        fd, path = tempfile.mkstemp(prefix="shoal-fleet-", dir=_shared_dir())
        self._shm_path.append(path)
        with os.fdopen(fd, "r+b") as f:
            f.truncate(size)
            self._shm = mmap.mmap(f.fileno(), size)
        self._cmd = np.ndarray((n,), dtype=float, buffer=self._shm)
        self._raw = np.ndarray((n, RAW_COLS), dtype=float, buffer=self._shm, offset=8 * n)
        self._raw[:] = np.nan
        self._finalizer = weakref.finalize(self, _shutdown, self._procs, self._conns, self._shm_path)
        # a fresh interpreter running this module (not multiprocessing's spawn, which would
        # re-import the caller's main script), with this package first on its path
        env = dict(os.environ)
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        for w in range(w_count):
            mine, theirs = socket.socketpair()
            try:
                p = subprocess.Popen([sys.executable, "-m", "fdm.fleet_workers", str(theirs.fileno())],
                                     pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, env=env)
            finally:
                theirs.close()  # the worker holds the only other end: its death is our EOF
            self._procs.append(p)
            conn = Connection(mine.detach())
            self._conns.append(conn)
            conn.send_bytes(pickle.dumps((os.getpid(), path, n, w, w_count, self._fleet_kwargs)))
        try:
            self._collect(range(w_count))
        finally:
            _unlink(self._shm_path)

    def _rebuild(self) -> None:
        self._flying_idx = np.flatnonzero(self._flying)
        self._parked_idx = np.flatnonzero(~self._flying)
        if self._shm is None:
            self._spawn()

    def begin_step(self, dt_s: float) -> None:
        """Wake the workers for the next :meth:`step` now: they fly it while the caller
        logs the tick it has just decided; :meth:`step` collects it. Until then the shared
        block is being rewritten, so the state and headings read are the ones kept from the
        last step, and any other call is refused."""
        if self._in_flight is not None:
            raise RuntimeError("WorkerFleet.begin_step: a step is already in flight")
        n_sub = self._steps_for(dt_s)
        self._psi_seen = self._raw[self._flying_idx, RAW_COLS - 1].copy()
        self._send_step(n_sub)
        self._in_flight = n_sub

    def _send_step(self, n_sub: int) -> None:
        msg = _STEP + struct.pack(_STEP_FMT, n_sub, 1 if self._commanded else 0)
        for w, c in enumerate(self._conns):
            try:
                c.send_bytes(msg)
            except OSError:
                self._died(w)
        self._commanded = False

    def _advance(self, n_sub: int) -> None:
        begun = self._in_flight
        if begun is not None and begun != n_sub:  # refused before anything is collected or counted:
            # the begun step stays in flight, for a step() of its own length to finish
            raise RuntimeError(f"WorkerFleet.step: {n_sub} FDM steps asked, {begun} begun by begin_step")
        self._in_flight = None
        if begun is None:
            self._send_step(n_sub)
        self._collect(range(self._n_workers))
        self._psi_seen = None

    def _launch(self, todo: list[int]) -> None:
        self._ask({w: ("launch", (ids, self._park_pos[ids], self._park_course[ids], self._alt_sp[ids],
                                  self._airspeed_sp[ids], self._bank_cmd[ids]))
                   for w, ids in self._shares(todo)})
        for i in todo:
            self._flying[i] = True
            self.launches += 1

    def _drop(self, idx: np.ndarray) -> None:
        self._ask({w: ("park", (ids, self._park_pos[ids], self._park_course[ids])) for w, ids in self._shares(idx)})

    def _shares(self, idx):
        """(worker, its aircraft among ``idx``) for each worker that flies some of them."""
        idx = np.asarray(idx, dtype=np.int64)
        owner = self._owner[idx]
        return [(int(w), idx[owner == w]) for w in np.unique(owner)]

    def _apply_altitude_offsets(self) -> None:
        self._ask({w: ("altitude", (self._alt_off,)) for w in range(self._n_workers)})

    def _raw_reads(self) -> np.ndarray:
        return self._raw[self._flying_idx, :RAW_COLS - 1].ravel()

    def _psi(self) -> np.ndarray:
        if self._psi_seen is not None:  # a step is in flight: the yaws as they were
            return self._psi_seen
        return self._raw[self._flying_idx, RAW_COLS - 1]

    # ------------------------------------------------------------ messaging
    def _ask(self, calls: dict) -> None:
        """Send each worker w its call ``calls[w]`` = (op, args), then wait for every answer."""
        if self._in_flight is not None:
            raise RuntimeError("WorkerFleet: a step begun by begin_step must be finished by step() first")
        for w, call in calls.items():
            try:
                self._conns[w].send_bytes(_CALL + pickle.dumps(call))
            except OSError:
                self._died(w)
        self._collect(calls.keys())

    def _collect(self, workers) -> None:
        """Wait for one answer from each of ``workers``; raise the first error one reports."""
        error = None
        for w in workers:
            try:
                ans = self._conns[w].recv_bytes()
            except (EOFError, OSError):
                self._died(w)
            if ans[:1] == _ERR and error is None:
                kind, text = pickle.loads(ans[1:])
                error = (ValueError if kind == "ValueError" else RuntimeError)(text)
        if error is not None:
            raise error

    def _died(self, w: int) -> None:
        p = self._procs[w]
        try:
            code = p.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            code = None
        if code is None:
            how = "its pipe closed"
        elif code < 0:
            how = f"killed by {signal.Signals(-code).name}"
        else:
            how = f"exit status {code}"
        ids = np.flatnonzero(self._owner == w)
        flying = [int(i) for i in ids if self._flying[i]]
        flew = f"it flew aircraft {flying}" if flying else f"it flew none yet (its share: aircraft {ids.tolist()})"
        raise WorkerDied(f"JSBSim worker {w} (pid {p.pid}) died ({how}); {flew}")


__all__ = ["RAW_COLS", "WorkerDied", "WorkerFleet", "default_workers"]


if __name__ == "__main__":  # a worker: python -m fdm.fleet_workers FD
    _worker_main(int(sys.argv[1]))
