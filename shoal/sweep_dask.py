"""The Dask engine of ``shoal sweep --scheduler``: a sweep's runs as tasks on a Dask cluster.

``--scheduler local`` starts a LocalCluster on this machine (``--workers`` processes or one
per core, one thread each); ``--scheduler tcp://HOST:PORT`` uses a running cluster (a
``dask scheduler`` with ``dask worker`` processes, or one started by dask-jobqueue). Each
task is :func:`shoal.sweep.run_one` on one run, the same function the local pool calls, and
its row comes back to :func:`shoal.sweep.run_sweep`, which writes results.csv as with the
local pool: same run ids, same figures, same resume.

Two kinds of failure, kept apart:

* a run that raises is caught inside the task by ``run_one`` (as in the local pool) and
  comes back as an error row; Dask never sees an exception, so it never retries it;
* a worker that dies (killed, out of memory, its machine gone) takes its task with it; the
  scheduler puts the task back on another worker, up to its ``allowed-failures`` times
  (``retries`` here for a LocalCluster; a running scheduler's own setting otherwise); past
  that the run is an error row naming the worker deaths.

Where a run's directory (``runs/<run_id>/``: summary.json, error.txt, with --keep-logs the
Parquet logs) is written:

* ``shared_dir`` given (``--shared-dir DIR``; a LocalCluster uses the --out directory): the
  workers write ``DIR/runs/<run_id>/`` themselves. Before the sweep a marker file written in
  DIR by this process is looked for by every worker; a worker that cannot see it stops the
  sweep with an error naming the worker (and a worker that joins later and cannot see it
  makes its runs error rows), rather than leaving the logs on some worker's local disk.
* no shared_dir (a running cluster without --shared-dir): each worker flies in a temporary
  directory and sends the run directory's files back with the row; they are written into
  ``OUT/runs/<run_id>/`` here, so the output is laid out as with the local pool.
"""

from __future__ import annotations

import os
import secrets
import shutil
import tempfile
import time
from pathlib import Path

from shoal.sweep import Engine, RecordFn, SweepError, Task, run_one

#: a LocalCluster's retries of a run whose worker died (distributed.scheduler.allowed-failures)
DEFAULT_RETRIES = 3
_MARKER = ".shoal-shared-dir"  # + "-<this sweep's token>": two sweeps on one directory keep their own


def _worker_versions() -> dict[str, str]:
    """What a worker (or this process) runs: the packages a run's figures depend on."""
    import platform
    from importlib import metadata

    out = {"python": platform.python_version()}
    for pkg in ("shoal", "numpy", "numba", "jsbsim", "pyarrow"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def _sees_marker(path: str, token: str) -> bool:
    try:
        return Path(path).read_text() == token
    except OSError:
        return False


def _error(task: dict, msg: str) -> dict:
    return {"row": {"run_id": task["run_id"], "duration_s": task.get("duration_s"), "status": "error",
                    "error": msg, "wall_time_s": 0.0}, "files": None}


def fly(task: dict, shared_dir: str | None, token: str, versions: dict[str, str] | None = None) -> dict:
    """One run on a worker: ``{"row": run_one's row, "files": {name: bytes} or None}``.
    ``versions``: the client's (:func:`_worker_versions`); a worker that joined after the
    start-up check and runs other versions makes the run an error row instead of flying it."""
    if versions is not None:
        mine = _worker_versions()
        diff = {k: (mine.get(k), v) for k, v in versions.items() if mine.get(k) != v}
        if diff:
            return _error(task, f"worker {_worker_address()} runs other versions than the sweep's machine: "
                          + ", ".join(f"{k} {w} (there {h})" for k, (w, h) in diff.items()))
    if shared_dir is not None:
        if not _sees_marker(os.path.join(shared_dir, f"{_MARKER}-{token}"), token):
            msg = (f"worker {_worker_address()} cannot see the shared directory {shared_dir} "
                   f"(no {_MARKER}-{token} written by this sweep there); mount it on the workers at the same "
                   f"path, or leave --shared-dir out to have the run directories sent back")
            return _error(task, msg)
        task = dict(task, run_dir=os.path.join(shared_dir, "runs", task["run_id"]))
        return {"row": run_one(task), "files": None}
    tmp = tempfile.mkdtemp(prefix="shoal-run-")
    try:
        run_dir = Path(tmp) / task["run_id"]
        row = run_one(dict(task, run_dir=str(run_dir)))
        files = {p.relative_to(run_dir).as_posix(): p.read_bytes()
                 for p in sorted(run_dir.rglob("*")) if p.is_file()} if run_dir.is_dir() else {}
        return {"row": row, "files": files}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class DaskEngine(Engine):
    """Runs a sweep's tasks on a Dask cluster; a context manager (the cluster it started, if
    any, is closed on exit). The client connects on first use, so a sweep with nothing left
    to run starts nothing."""

    def __init__(self, scheduler: str, *, workers: int | None = None, shared_dir: str | Path | None = None,
                 retries: int | None = DEFAULT_RETRIES, dashboard_address: str | None = "127.0.0.1:8787") -> None:
        if scheduler != "local" and "://" not in scheduler:
            raise SweepError(f"--scheduler: expected 'local' or a scheduler address such as tcp://HOST:8786, "
                             f"got {scheduler!r}")
        if workers is not None and scheduler != "local":
            raise SweepError("--workers: only with --scheduler local (a running cluster has its own workers)")
        self.scheduler, self.workers, self.retries = scheduler, workers, retries
        self.shared_dir = None if shared_dir is None else str(Path(shared_dir).resolve())
        self.dashboard_address = dashboard_address
        self.client = None
        self.cluster = None
        self._token = secrets.token_hex(8)
        self.warm_here = scheduler == "local"  # a LocalCluster's workers share this machine's numba cache
        self._versions: dict[str, str] | None = None  # this machine's, set by the start-up check
        self._marker: Path | None = None
        self._out = Path(".")

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> "DaskEngine":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self, timeout_s: float | None = None) -> None:
        """Close the client and the cluster this engine started. ``timeout_s`` (a stop): give
        each that long, then kill the LocalCluster's worker processes that are still there: a
        worker busy flying a run (CPU-bound, on a loaded machine) can take minutes to close."""
        if self._marker is not None:
            self._marker.unlink(missing_ok=True)
            self._marker = None
        def shut(part) -> None:
            if part is None:
                return
            if timeout_s is None:
                part.close()
                return
            try:
                part.close(timeout=timeout_s)
            except Exception:  # noqa: BLE001 -- stopping: the workers are killed below either way
                pass

        client, cluster, self.client, self.cluster = self.client, self.cluster, None, None
        try:
            try:
                shut(client)  # the client first: it talks to the cluster
            finally:
                shut(cluster)
        finally:
            if timeout_s is not None and self.scheduler == "local":
                _kill_local_workers()

    def _connect(self, out: Path) -> None:
        if self.client is not None:
            return
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError as exc:
            raise SweepError(f"--scheduler needs Dask's distributed package ({exc}): "
                             f"pip install -e '.[dask]' from shoal's checkout") from None

        if self.scheduler == "local":
            if self.shared_dir is None:
                self.shared_dir = str(out.resolve())  # the workers are on this machine
            with dask.config.set({"distributed.scheduler.allowed-failures": self.retries}):
                self.cluster = LocalCluster(n_workers=self.workers or os.cpu_count() or 1, threads_per_worker=1,
                                            processes=True, dashboard_address=self.dashboard_address,
                                            memory_limit=0)  # no nanny memory kill: resources.check sizes runs
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(self.scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise SweepError(f"--scheduler {self.scheduler}: cannot reach the Dask scheduler: {exc}") from None
            try:  # a lambda travels by value: the scheduler need not have shoal
                self.retries = int(self.client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.allowed_failures))
            except Exception:
                self.retries = None
        self._check_workers()

    def _check_workers(self) -> None:
        """Every worker runs the same versions as this process and sees the shared directory."""
        assert self.client is not None
        if not self.client.scheduler_info(n_workers=-1)["workers"]:
            try:
                self.client.wait_for_workers(1, timeout=60)
            except TimeoutError:
                raise SweepError(f"--scheduler {self.scheduler}: no worker joined the cluster within 60 s "
                                 f"(start some: dask worker {self.client.scheduler.address} --nthreads 1)") from None
        here = self._versions = _worker_versions()
        try:
            theirs = self.client.run(_worker_versions)
        except (ImportError, AttributeError) as exc:  # shoal missing (or another shoal) on a worker
            raise SweepError(f"--scheduler {self.scheduler}: a worker cannot run shoal's tasks ({type(exc).__name__}: "
                             f"{exc}); install shoal (the same version as here) on every worker") from None
        for addr, v in sorted(theirs.items()):
            diff = {k: (v.get(k), here[k]) for k in here if v.get(k) != here[k]}
            if diff:
                raise SweepError(f"worker {addr} runs other versions than this machine: " + ", ".join(
                    f"{k} {w} (here {h})" for k, (w, h) in diff.items()) + "; a run's figures depend on them, "
                    "install the same ones on every worker")
        if self.shared_dir is not None:
            marker = Path(self.shared_dir) / f"{_MARKER}-{self._token}"
            try:
                marker.parent.mkdir(parents=True, exist_ok=True)
                marker.write_text(self._token)
                self._marker = marker
            except OSError as exc:
                raise SweepError(f"--shared-dir {self.shared_dir}: cannot write there: {exc.strerror or exc}") from None
            seen = self.client.run(_sees_marker, str(marker), self._token)
            blind = sorted(a for a, ok in seen.items() if not ok)
            if blind:
                raise SweepError(f"--shared-dir {self.shared_dir}: not visible from worker(s) {', '.join(blind)} "
                                 f"(they do not see {marker}); mount it at the same path on every worker, or "
                                 f"leave --shared-dir out to have the run directories sent back")

    # ------------------------------------------------------------------ the engine

    def describe(self, n_tasks: int) -> str:
        info = self.client.scheduler_info(n_workers=-1) if self.client is not None else {"workers": {}}
        n = len(info["workers"])
        threads = sum(w.get("nthreads", 1) for w in info["workers"].values())
        kind = "a LocalCluster" if self.cluster is not None else "the Dask cluster"
        link = self.dashboard_link()
        retried = "per the scheduler's allowed-failures" if self.retries is None else f"up to {self.retries} time(s)"
        return (f"{kind} at {self.client.scheduler.address} ({n} worker(s), {threads} thread(s); a run whose "
                f"worker dies is retried {retried})" + (f"; dashboard {link}" if link else ""))

    def _deaths(self) -> str:
        return "more times than the scheduler's allowed-failures" if self.retries is None else \
            f"{self.retries + 1} time(s)"

    def dashboard_link(self) -> str | None:
        if self.client is None:
            return None
        try:
            if "dashboard" not in self.client.scheduler_info(n_workers=0).get("services", {}):
                return None
            return self.client.dashboard_link
        except (KeyError, AttributeError):
            return None

    def prepare(self, out: Path) -> None:
        """Connect (or start the LocalCluster) and check the workers; :func:`run_sweep` calls it."""
        self._out = Path(out)
        self._connect(self._out)

    def run(self, tasks: list[Task], record: RecordFn) -> None:
        from distributed import as_completed
        from distributed.scheduler import KilledWorker

        out = self._out
        client = self.client
        futs = {}
        for run, task in tasks:
            fut = client.submit(fly, task, self.shared_dir, self._token, self._versions, key=f"shoal-{run.run_id}-{self._token}",
                                pure=False)
            futs[fut] = run
        try:
            for fut in _completed(as_completed(list(futs))):
                run = futs.pop(fut)
                try:
                    res = fut.result()
                except KilledWorker as exc:
                    res = {"row": {"status": "error", "wall_time_s": 0.0, "error":
                                   f"worker process died {self._deaths()} flying this run "
                                   f"(the last: {getattr(exc.last_worker, 'address', '?')})"},
                           "files": None}
                except Exception as exc:  # the task did not run (could not be sent or unpickled)
                    res = {"row": {"status": "error", "wall_time_s": 0.0,
                                   "error": " ".join(f"{type(exc).__name__}: {exc}".split())}, "files": None}
                if res["files"] is not None:
                    try:
                        _write_run_dir(out / "runs" / run.run_id, res["files"])
                    except OSError as exc:
                        res["row"].update(status="error", error=f"cannot write {out / 'runs' / run.run_id}: "
                                                                f"{exc.strerror or exc}")
                record(run, res["row"])
        except BaseException:  # Ctrl-C or SIGTERM: drop what has not finished; the rows written stay
            if self.cluster is None:  # a running cluster's workers would fly on: cancel there
                try:
                    client.cancel(list(futs), force=True)
                except Exception:  # noqa: BLE001 -- stopping: the interrupt is what is raised
                    pass
            else:  # our own workers: their runs are dropped, so they go at once, not after them
                _kill_local_workers()
            self.close(timeout_s=STOP_TIMEOUT_S)  # a LocalCluster's worker processes go with it
            raise


def _completed(ac):
    """The futures of ``ac`` (distributed.as_completed) as they finish, waiting in short
    sleeps, not in one blocking wait: a SIGINT or SIGTERM the kernel hands to one of Dask's
    threads does not interrupt a wait in the main thread, which then slept on until a run
    finished (hours; seen: the sweep hung on Ctrl-C in about 1 stop in 4). Python raises the
    signal in the main thread at the end of the next short sleep."""
    while not ac.is_empty():
        batch = ac.next_batch(block=False)
        if not batch:
            time.sleep(0.1)
        yield from batch


#: on a stop, how long the client and then the LocalCluster get to close before its workers are killed
STOP_TIMEOUT_S = 10.0


def _kill_local_workers() -> None:
    """Kill this process's multiprocessing children (a LocalCluster's worker processes) still alive."""
    import multiprocessing

    for p in multiprocessing.active_children():
        p.kill()
    for p in multiprocessing.active_children():
        p.join(timeout=5.0)


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):  # not in a Dask worker
        return f"pid {os.getpid()}"


def _write_run_dir(run_dir: Path, files: dict[str, bytes]) -> None:
    """A run's files as a worker sent them; a name that would leave ``run_dir`` (absolute,
    or with a '..' part) is refused: a worker is not trusted with this machine's paths."""
    for name in files:
        parts = Path(name).parts
        if not parts or Path(name).is_absolute() or ".." in parts:
            raise OSError(f"a worker sent a file name outside its run directory: {name!r}")
    if run_dir.is_dir():
        shutil.rmtree(run_dir)
    elif run_dir.exists():
        run_dir.unlink()
    for name, data in files.items():
        p = run_dir / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)

