"""Where tasks run: long-lived local worker processes (:class:`LocalExecutor`), or a Dask cluster
(:class:`DaskExecutor`, accuracy tasks only).

Locally, one worker process per engine (``python -m harness.worker --serve``, started by the
interpreter ``interpreter(task)`` gives: the hook for engine versions in environments of their own)
is fed task after task, so its imports and start are paid once. In this process's own environment the
workers are forked from one :class:`ForkServer` that has imported the worker and evaluated the reference
once (1.3 CPU s a worker otherwise: 9 workers in a default report). A worker that crashes or outlives
the timeout is killed with its process group and costs only the task it was running; the next task
of its engine gets a new worker. Every worker runs in a process group of its own; SIGTERM or Ctrl-C
during a run ends all of them, prints one line and exits 143 or 130 (:class:`Interrupted`).
"""

from __future__ import annotations

import atexit
import json
import os
import resource
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from harness import envs
from harness.memory import cpu_seconds
from harness.results import ArrayFile, write_atomic

WORKER_ENV = {"PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


@dataclass
class Job:
    """One task to run: its description and the stem its worker writes the result under."""

    task: dict
    stem: Path
    key: str = ""  # the worker that may run it: tasks of one key share a worker process


@dataclass
class Outcome:
    """How a job ended: ``failure`` (no result: crashed, hung), ``note`` (a result, then a crash)."""

    failure: str | None = None
    note: str | None = None
    seconds: float = 0.0


class Interrupted(SystemExit):
    """SIGTERM or SIGINT during a run: the workers are ended; exits 128 + the signal's number."""

    def __init__(self, signum: int):
        super().__init__(128 + signum)
        self.signum = signum


@dataclass
class _Worker:
    key: str
    proc: subprocess.Popen
    log: Path
    job: int | None = None
    started: float = 0.0
    log_offset: int = 0

    def submit(self, i: int, job: Job) -> None:
        self.job, self.started = i, time.monotonic()
        self.log_offset = self.log.stat().st_size if self.log.is_file() else 0
        self.proc.stdin.write(f"{job.stem}\n")
        self.proc.stdin.flush()

    def last_error_line(self) -> str:
        try:
            with open(self.log, "rb") as f:
                f.seek(self.log_offset)
                lines = f.read().decode(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return lines[-1] if lines else ""

    def kill(self) -> None:
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self.proc.wait()


class ForkServer:
    """``python -m harness.worker --zygote`` (:func:`harness.worker.zygote`): workers forked ready to run.

    One at a time in this process (:meth:`shared`, for one interpreter and environment; another replaces
    it), kept between runs (a report's accuracy tasks and then its timings) and ended at exit. Measured
    on a default report: each of its 9 workers started with the worker imported and the reference's
    compiled loops loaded, instead of paying 1.3 CPU s for them (the server pays them once)."""

    _current: ForkServer | None = None

    @classmethod
    def cpu_seconds(cls) -> float:
        """CPU seconds of the running server and of the workers it forked that have ended (once a server
        is closed and waited for, the operating system counts them among this process's children)."""
        return cls._current.own_cpu + cls._current.workers_cpu if cls._current is not None else 0.0

    @classmethod
    def shared(cls, python: str, env: dict, log_dir: Path) -> ForkServer | None:
        """The running server for ``(python, env)`` and this working directory, started if need be; None where there is no fork (or
        no ``os.pidfd_open`` to wait for a worker that is not this process's child)."""
        if not hasattr(os, "fork") or not hasattr(os, "pidfd_open"):
            return None
        key = (python, tuple(sorted(env.items())), os.getcwd())  # a task's paths may be relative
        current = cls._current
        if current is None or current.key != key or current.proc.poll() is not None:
            if current is not None:
                current.close()
            cls._current = current = cls(key, python, env, log_dir)
        return current

    def __init__(self, key, python: str, env: dict, log_dir: Path):
        self.key, self.own_cpu, self.workers_cpu = key, 0.0, 0.0
        self.sock, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.log = log_dir / f"fork-server-{os.getpid()}-{time.monotonic_ns()}.stderr.log"
        with theirs, open(self.log, "wb") as err:
            self.proc = subprocess.Popen([python, "-m", "harness.worker", "--zygote", str(theirs.fileno())],
                                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err, env=env,
                                         pass_fds=[theirs.fileno()], start_new_session=True)
        atexit.register(self.close)

    def fork(self, log: Path) -> _Forked:
        """A worker (``serve()``) whose stderr goes to ``log``, with pipes to its stdin and stdout."""
        to_r, to_w = os.pipe()
        from_r, from_w = os.pipe()
        with open(log, "wb") as err:
            socket.send_fds(self.sock, [b"fork"], [to_r, from_w, err.fileno()])
        os.close(to_r)
        os.close(from_w)
        pid, = self._answer()
        return _Forked(self, int(pid), os.fdopen(to_w, "w"), os.fdopen(from_r, "r"))

    def exit_code(self, pid: int) -> int:
        """The exit code of a worker that has ended (its zombie reaped by the server, its parent)."""
        self.sock.send(f"wait {pid}".encode())
        code, cpu = self._answer()
        self.workers_cpu += float(cpu)
        return int(code)

    def _answer(self) -> list[str]:
        """The server's answer, less its own CPU seconds (kept in ``own_cpu``)."""
        answer = self.sock.recv(256)
        if not answer:
            raise RuntimeError(f"it ended with exit code {self.proc.wait()}")
        *fields, own = answer.decode().split()
        self.own_cpu = float(own)
        return fields

    def close(self) -> None:
        """Its socket closed, the server ends; its log is kept only if it failed."""
        self.sock.close()
        try:
            code = self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            code = self.proc.wait()
        if code == 0 and self.log.is_file():
            self.log.unlink()
        atexit.unregister(self.close)
        if ForkServer._current is self:
            ForkServer._current = None


class _Forked:
    """A worker forked by a :class:`ForkServer`, with the part of ``subprocess.Popen``'s interface the
    executor uses (``pid``, ``stdin``, ``stdout``, ``wait``, ``returncode``)."""

    def __init__(self, server: ForkServer, pid: int, stdin, stdout):
        self.server, self.pid, self.stdin, self.stdout = server, pid, stdin, stdout
        self.returncode: int | None = None
        self._ended = os.pidfd_open(pid)  # readable once the worker has ended (it is not this process's child)

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            if not select.select([self._ended], [], [], timeout)[0]:
                raise subprocess.TimeoutExpired(f"worker {self.pid}", timeout)
            self.returncode = self.server.exit_code(self.pid)
            os.close(self._ended)
        return self.returncode


def children_cpu_seconds() -> float:
    """CPU seconds (user + system) of this process's ended children and of the workers forked for it."""
    return cpu_seconds(resource.getrusage(resource.RUSAGE_CHILDREN)) + ForkServer.cpu_seconds()


def crash_reason(code: int, last_line: str) -> str:
    """Why a worker process ended without a result: its exit status and its last line on stderr."""
    how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
    return f"the worker process crashed ({how})" + (f": {last_line}" if last_line else "")


@dataclass
class LocalExecutor:
    """Up to ``jobs`` tasks at once in long-lived worker processes (one per key and busy slot)."""

    jobs: int = 1
    timeout: float = 300.0
    log_dir: Path = Path("reports/runs")
    interpreter: Callable[[dict], str] = field(default=lambda task: sys.executable)

    def run(self, jobs: list[Job], done: Callable[[int, Outcome], None]) -> None:
        """Run every job; ``done(index, outcome)`` as each ends (in the order they end)."""
        workers: list[_Worker] = []
        try:
            with _ending_on_signals(lambda: [w.kill() for w in workers], self.log_dir):
                self._loop(jobs, done, workers)
        finally:
            _close(workers)

    def _spawn(self, job: Job) -> _Worker:
        log = Path(self.log_dir) / f"worker-{job.key}-{os.getpid()}-{time.monotonic_ns()}.stderr.log"
        python, env = self.interpreter(job.task), dict(os.environ, **WORKER_ENV)
        server = ForkServer.shared(python, env, Path(self.log_dir)) if python == sys.executable else None
        if server is not None:
            try:
                return _Worker(job.key, server.fork(log), log)
            except (OSError, RuntimeError) as exc:  # the server is gone: this worker starts on its own
                print(f"harness: the fork server failed ({exc}; its log: {server.log}); this worker starts on "
                      "its own", file=sys.stderr)
                server.close()
        # stderr to a file, not a pipe: an engine that writes a lot (DART warns per link) would fill a
        # pipe nobody reads, and block
        with open(log, "wb") as err:
            proc = subprocess.Popen([python, "-m", "harness.worker", "--serve"],
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err, text=True,
                                    env=env, start_new_session=True)
        return _Worker(job.key, proc, log)

    def _loop(self, jobs: list[Job], done, workers: list[_Worker]) -> None:
        pending = list(range(len(jobs)))
        while pending or any(w.job is not None for w in workers):
            busy = [w for w in workers if w.job is not None]
            while pending and len(busy) < max(1, self.jobs):
                idle = {w.key: w for w in workers if w.job is None}
                live = {w.key for w in workers}
                # a job whose engine's worker is free; else one of an engine without a worker yet; else any
                i = next((i for i in pending if jobs[i].key in idle), None)
                if i is None:
                    i = next((i for i in pending if jobs[i].key not in live), pending[0])
                pending.remove(i)
                worker = idle.get(jobs[i].key)
                if worker is None:
                    worker = self._spawn(jobs[i])
                    workers.append(worker)
                worker.submit(i, jobs[i])
                busy.append(worker)
            ready, _, _ = select.select([w.proc.stdout for w in busy], [], [], 0.05)
            for w in busy:
                i, elapsed = w.job, time.monotonic() - w.started
                if w.proc.stdout in ready:
                    line = w.proc.stdout.readline()
                    if line.startswith("done "):
                        w.job = None
                        done(i, Outcome(seconds=elapsed))
                        continue
                    outcome = Outcome(seconds=elapsed)
                    reason = crash_reason(w.proc.wait(), w.last_error_line())
                    if Path(f"{jobs[i].stem}.json").is_file():  # results written, then a crash
                        outcome.note = f"the worker exited abnormally after writing its results ({reason})"
                    else:
                        outcome.failure = reason
                elif elapsed > self.timeout:
                    w.kill()
                    outcome = Outcome(f"timed out after {self.timeout:g} s (the engine hung or is too slow)",
                                      seconds=elapsed)
                else:
                    continue
                if outcome.failure:
                    ArrayFile.remove_partial(jobs[i].stem)
                workers.remove(w)
                done(i, outcome)


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


@contextmanager
def _ending_on_signals(end: Callable[[], object], kept):
    """SIGTERM and SIGINT raise :class:`Interrupted` inside the block: ``end()`` stops the work, one
    line says so, and the exit code is 128 + the signal's number."""
    previous = {s: signal.signal(s, _raise_interrupted) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    except Interrupted as exc:
        end()
        print(f"harness: stopped by {signal.Signals(exc.signum).name}: every worker process ended; finished "
              f"tasks are kept under {kept}, run the same command again to resume", file=sys.stderr)
        raise
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _close(workers: list[_Worker]) -> None:
    """Idle workers end when their input closes; any still alive after a moment is killed."""
    for w in workers:
        try:
            w.proc.stdin.close()
        except OSError:
            pass
    deadline = time.monotonic() + 5
    for w in workers:
        try:
            w.proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            w.kill()
        w.proc.stdout.close()
        if w.log.is_file() and w.proc.returncode == 0:
            w.log.unlink()


def run_isolated(task_json: str, timeout: float) -> tuple[str | None, bytes | None, str | None]:
    """One task in a subprocess of its own process group (``python -m harness.worker TASK.json``), on
    whatever machine calls this (a Dask worker): ``(result JSON, result NPZ, None)`` or
    ``(None, None, why there is none)``."""
    import socket
    import tempfile

    task = json.loads(task_json)
    if not Path(task["urdf"]).is_file():
        return None, None, (f"{task['urdf']} is not on the Dask worker {socket.gethostname()}: the workers need "
                            "the robots at the same paths as the runner (a shared filesystem or the same install)")
    try:
        python = envs.worker_python(task["engine"])  # a pinned version: its environment, built here once
    except envs.EnvError as exc:
        return None, None, f"no environment: {exc}"  # as harness.runner writes it
    with tempfile.TemporaryDirectory(prefix="rbd-harness-") as tmp:
        stem = Path(tmp) / "task"
        Path(f"{stem}.task.json").write_text(task_json)
        with open(f"{stem}.stderr.log", "wb") as err:
            proc = subprocess.Popen([python, "-m", "harness.worker", f"{stem}.task.json"],
                                    stdout=subprocess.DEVNULL, stderr=err, env=dict(os.environ, **WORKER_ENV),
                                    start_new_session=True)
        try:
            code = proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return None, None, f"timed out after {timeout:g} s (the engine hung or is too slow)"
        if Path(f"{stem}.json").is_file():
            return Path(f"{stem}.json").read_text(), Path(f"{stem}.npz").read_bytes(), None
        lines = Path(f"{stem}.stderr.log").read_text(errors="replace").strip().splitlines()
        return None, None, crash_reason(code, lines[-1] if lines else "")


@dataclass
class DaskExecutor:
    """The jobs on an existing Dask cluster (``dask.distributed``, scheduler at ``scheduler``): each
    in a subprocess on a Dask worker (:func:`run_isolated`), its result written here under the job's
    stem, so the cache and resume work as with local workers. ``jobs`` tasks in flight at once at
    most (0: as many as the cluster takes)."""

    scheduler: object  # an address "tcp://host:8786", or a distributed.LocalCluster / Client
    jobs: int = 0
    timeout: float = 300.0

    def run(self, jobs: list[Job], done: Callable[[int, Outcome], None]) -> None:
        from distributed import Client, as_completed

        if not jobs:
            return
        client = Client(self.scheduler, set_as_default=False)
        futures: dict = {}
        try:
            with _ending_on_signals(lambda: client.cancel(list(futures)), "the cache"):
                pending = list(enumerate(jobs))
                window = self.jobs if self.jobs > 0 else len(jobs)

                def submit():
                    i, job = pending.pop(0)
                    f = client.submit(run_isolated, json.dumps(job.task), self.timeout, pure=False)
                    futures[f] = (i, job, time.monotonic())
                    return f

                running = as_completed([submit() for _ in range(min(window, len(pending)))], loop=client.loop)
                for f in running:
                    i, job, t0 = futures.pop(f)
                    done(i, self._outcome(f, job, time.monotonic() - t0))
                    if pending:
                        running.add(submit())
        finally:
            client.close()

    @staticmethod
    def _outcome(future, job: Job, seconds: float) -> Outcome:
        try:
            text, npz, failure = future.result()
        except Exception as exc:  # noqa: BLE001 - the cluster lost the task (a worker died): its row only
            return Outcome(f"the Dask cluster lost the task ({type(exc).__name__}: {exc})", seconds=seconds)
        if failure:
            return Outcome(failure, seconds=seconds)
        write_atomic(f"{job.stem}.npz", npz)
        write_atomic(f"{job.stem}.json", text.encode())
        return Outcome(seconds=seconds)
