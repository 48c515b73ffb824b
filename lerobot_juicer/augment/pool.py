"""Run per-seed jobs in N worker processes (or in this process for N = 1), driven by a `SeedPlan`.

A job is built once per worker by `make_job(cfg)` (a module-level function, so that it can be imported by
spawned workers) and then called with one seed at a time; it returns a result dict with at least "kept".
The coordinator hands each idle worker the plan's next seed and calls `on_result(seed, result)` as results
arrive. Workers ignore SIGINT (Ctrl-C goes to the coordinator, which stops them) and die with their
coordinator (PR_SET_PDEATHSIG on Linux, against the forkserver that forks them, plus a check that the
coordinator's pid is alive), so a killed run leaves no orphans.
"""

from __future__ import annotations

import importlib
import multiprocessing as mp
import os
import queue
import signal
import sys
import traceback
from collections.abc import Callable

from lerobot_juicer.augment.shards import SeedPlan


class WorkerError(RuntimeError):
    pass


def _die_with_parent() -> None:
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except OSError:
            pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _resolve(path: str) -> Callable:
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


def _worker_main(make_job_path: str, cfg: dict, worker: int, tasks, results, parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    try:
        job = _resolve(make_job_path)(cfg)
    except BaseException:  # noqa: BLE001 - reported to the coordinator
        results.put(("error", worker, None, traceback.format_exc()))
        return
    while True:
        try:
            seed = tasks.get(timeout=1.0)
        except queue.Empty:
            if not _alive(parent):  # the coordinator (not our parent under forkserver) is gone
                return
            continue
        if seed is None:
            return
        try:
            results.put(("done", worker, seed, job(seed)))
        except BaseException:  # noqa: BLE001
            results.put(("error", worker, seed, traceback.format_exc()))


def run_plan(plan: SeedPlan, num_workers: int, make_job_path: str, cfg: dict,
             on_result: Callable[[int, dict], None], poll: Callable[[], None] | None = None) -> None:
    """Try seeds until the plan needs no more (finished or capped). `make_job_path` = "module:function".

    `poll()` is called regularly from the coordinator (e.g. to publish). KeyboardInterrupt propagates after
    the workers are stopped; their unfinished episodes are thrown away by the writer protocol.
    """
    if num_workers < 1:
        raise ValueError(f"num_workers must be >= 1, got {num_workers}")
    if num_workers == 1:
        job = _resolve(make_job_path)(cfg)
        while (seed := plan.next_seed()) is not None:
            plan.start(seed)
            try:
                result = job(seed)
            except BaseException:
                plan.abandon(seed)
                raise
            plan.finish(seed, result)
            on_result(seed, result)
            if poll is not None:
                poll()
        return

    # forkserver: the server imports the job's module once and forks each worker from it (cheaper than N
    # spawned interpreters importing torch/lerobot/mujoco side by side), and no worker inherits the
    # coordinator's threads or GL state: each creates its own renderer.
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload([make_job_path.split(":")[0]])
    tasks, results = ctx.Queue(), ctx.Queue()
    procs = [ctx.Process(target=_worker_main, args=(make_job_path, cfg, w, tasks, results, os.getpid()),
                         daemon=True, name=f"juicer-worker-{w}") for w in range(num_workers)]
    for p in procs:
        p.start()
    idle = num_workers
    try:
        while True:
            while idle > 0 and (seed := plan.next_seed()) is not None:
                plan.start(seed)
                tasks.put(seed)
                idle -= 1
            if not plan.in_flight:
                break
            try:
                kind, worker, seed, payload = results.get(timeout=0.5)
            except queue.Empty:
                dead = [p for p in procs if p.exitcode is not None]
                if dead:
                    raise WorkerError(f"worker {dead[0].name} exited with code {dead[0].exitcode} "
                                      f"while seeds {sorted(plan.in_flight)} were being recorded")
                if poll is not None:
                    poll()
                continue
            if kind == "error":
                where = f"seed {seed}" if seed is not None else "start-up"
                raise WorkerError(f"worker {worker} failed at {where}:\n{payload}")
            plan.finish(seed, payload)
            idle += 1
            on_result(seed, payload)
            if poll is not None:
                poll()
    finally:
        for _ in procs:
            try:
                tasks.put_nowait(None)
            except Exception:  # noqa: BLE001
                pass
        for p in procs:
            if p.is_alive() and plan.in_flight:
                p.terminate()
        for p in procs:
            p.join(timeout=10)
            if p.is_alive():
                p.kill()
                p.join(timeout=5)
        for seed in list(plan.in_flight):
            plan.abandon(seed)
        tasks.close()
        results.close()
