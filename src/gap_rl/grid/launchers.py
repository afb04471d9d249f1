"""Where tasks run: in this process, in a local process pool, or as Ray tasks.

A launcher has ``capacity`` (tasks in flight at once), ``submit(fn, *args) -> handle``,
``wait(handles) -> [(handle, result)]`` (at least one finished) and ``close()``. Task
functions never raise for ordinary errors; a worker that dies is reported as a
``{"status": "lost"}`` result.
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor
from concurrent.futures import wait as futures_wait

from gap_rl.numerics import cpu_isa_env
from gap_rl.parent_death import end_with_parent

__all__ = ["InlineLauncher", "ProcessLauncher", "RayLauncher", "make_launcher", "run_all", "RayUnavailable"]


def _lost(args, exc) -> dict:
    node = args[1] if len(args) > 1 else None
    key = getattr(node, "key", None) or getattr(node, "id", None)
    return {"node": "?", "key": key, "status": "lost", "error": f"worker lost: {type(exc).__name__}: {exc}"}


class InlineLauncher:
    """Runs each task to completion inside ``submit`` (``--workers 1``)."""

    capacity = 1

    def __init__(self):
        self._done = {}
        self._ids = itertools.count()

    def submit(self, fn, *args):
        h = next(self._ids)
        self._done[h] = fn(*args)
        return h

    def wait(self, handles):
        return [(h, self._done.pop(h)) for h in handles if h in self._done]

    def close(self):
        self._done.clear()


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def threads_per_worker(workers: int) -> int:
    """The launcher's share of the cores for each worker, unless ``OMP_NUM_THREADS`` says.

    Without a cap every worker's PyTorch (and each evaluation subprocess it starts) takes
    all the cores: two default-grid workers on a 2-core machine then run four busy threads
    and trained at 0.65-1.2 steps/s each, against 1.9-2.2 steps/s with one thread each.
    """
    env = os.environ.get("OMP_NUM_THREADS")
    if not env:
        return max(1, available_cores() // workers)
    try:
        n = int(env)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"OMP_NUM_THREADS={env!r}: expected a positive integer")
    return n


def _init_worker(n: int, parent: int) -> None:
    """Worker initializer: ends the worker with the grid (:func:`end_with_parent`) and caps
    its PyTorch, and through the environment the evaluation subprocesses it starts, at
    ``n`` threads."""
    end_with_parent(parent)
    os.environ["OMP_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = str(n)
    import torch  # noqa: PLC0415 - the tasks import it anyway; the launcher module need not

    torch.set_num_threads(n)


class ProcessLauncher:
    """``--workers N`` fresh (spawned) processes; each task is one call in one of them.

    Each worker gets :func:`threads_per_worker` threads (``self.threads``)."""

    def __init__(self, workers: int):
        if workers < 1:
            raise ValueError("workers must be >= 1")
        self.capacity = workers
        self.threads = threads_per_worker(workers)
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                         initializer=_init_worker, initargs=(self.threads, os.getpid()))
        self._args = {}

    def submit(self, fn, *args):
        fut = self._pool.submit(fn, *args)
        self._args[fut] = args
        return fut

    def wait(self, handles):
        done, _ = futures_wait(handles, return_when=FIRST_COMPLETED)
        out = []
        for fut in done:
            args = self._args.pop(fut)
            try:
                out.append((fut, fut.result()))
            except Exception as e:  # noqa: BLE001 - e.g. BrokenProcessPool after a crash
                out.append((fut, _lost(args, e)))
        return out

    def close(self):
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayUnavailable(RuntimeError):
    pass


def import_ray():
    try:
        import ray  # noqa: PLC0415
    except ImportError as e:
        raise RayUnavailable(
            "--launcher ray needs the 'ray' package, which is not installed in this environment "
            "(pip install 'ray[default]'); use --launcher local instead"
        ) from e
    return ray


class RayLauncher:
    """Ray tasks on a cluster (``address="auto"``, ``"host:port"``) or a new local instance
    (``address=None``). Every node must see the same results/shared folders (shared
    file system) and have gap_rl installed. Each task asks for ``num_cpus``/``num_gpus``.
    """

    def __init__(self, address: str | None = "auto", num_cpus: float = 1, num_gpus: float = 0,
                 capacity: int | None = None, init_kwargs: dict | None = None):
        ray = import_ray()
        self._ray = ray
        self._owns = False
        if not ray.is_initialized():
            kwargs = dict(init_kwargs or {})
            if address:
                kwargs["address"] = address
            ray.init(**kwargs)
            self._owns = True
        # Ray's workers do not inherit this process's environment: the CPU pin goes with each task
        pinned = {key: value for key, value in cpu_isa_env().items() if value is not None}
        self._remote = ray.remote(_ray_call).options(num_cpus=num_cpus, num_gpus=num_gpus, max_retries=0,
                                                     runtime_env={"env_vars": pinned})
        self.capacity = capacity or 10**9  # Ray queues what the cluster cannot start yet
        self._args = {}

    def submit(self, fn, *args):
        ref = self._remote.remote(fn, *args)
        self._args[ref] = args
        return ref

    def wait(self, handles):
        ready, _ = self._ray.wait(handles, num_returns=1)
        out = []
        for ref in ready:
            args = self._args.pop(ref)
            try:
                out.append((ref, self._ray.get(ref)))
            except Exception as e:  # noqa: BLE001 - worker crash, node loss
                out.append((ref, _lost(args, e)))
        return out

    def close(self):
        if self._owns:
            self._ray.shutdown()


def _ray_call(fn, *args):
    return fn(*args)


def make_launcher(kind: str, workers: int | None = None, address: str | None = "auto",
                  num_cpus: float = 1, num_gpus: float = 0):
    """``local``: ``workers`` processes (default 1 = in this process). ``ray``: at most
    ``workers`` tasks in flight (default: as many as Ray will queue)."""
    if kind == "local":
        return InlineLauncher() if (workers or 1) == 1 else ProcessLauncher(workers)
    if kind == "ray":
        return RayLauncher(address=address, num_cpus=num_cpus, num_gpus=num_gpus, capacity=workers)
    raise ValueError(f"unknown launcher {kind!r}; expected 'local' or 'ray'")


def run_all(calls: list[tuple[str, tuple]], fn, launcher, *, desc: str, progress: bool = True) -> list[tuple[str, dict]]:
    """``fn(*args)`` for each ``(label, args)`` of ``calls`` on ``launcher``, at most its
    ``capacity`` at once, then close it; ``[(label, result)]`` in the order they finished.
    ``fn`` must not raise (report failures in its result) and pickle for a process launcher."""
    from tqdm.auto import tqdm

    out, in_flight, queue = [], {}, list(calls)
    bar = tqdm(total=len(calls), desc=desc, unit="task", disable=not progress)
    try:
        while queue or in_flight:
            while queue and len(in_flight) < launcher.capacity:
                label, args = queue.pop(0)
                in_flight[launcher.submit(fn, *args)] = label
            for handle, result in launcher.wait(list(in_flight)):
                out.append((in_flight.pop(handle), result))
                bar.update(1)
    finally:
        bar.close()
        launcher.close()
    return out
