"""Where a sweep's runs execute: ``local`` (a process pool on this machine) or ``ray`` (Ray
tasks on a local Ray instance or a cluster). Both run the same function, ``work``, on the same
``Job`` (a run fully decided up front by the spec), so the rows do not depend on the engine,
the worker count or the order runs finish in; the caller sorts them by ``run``.

Each run is its own process's business: the pool's workers (spawned, SIGINT ignored: the sweep
process decides what Ctrl-C does) keep the base config loaded between runs; ``run_one`` builds
a fresh emulator and controller for each. Nothing is compiled at run time: the emulator's kernel
is the module ``sim_backend._kernel`` that ``pip install`` built, on every Ray node that has the
package installed.
"""

from __future__ import annotations

import dataclasses
import os
import signal
from pathlib import Path
from typing import Any, Callable

from hil import ONE_BLAS_THREAD

ENGINES = ("local", "ray")


@dataclasses.dataclass(frozen=True)
class Job:
    """What a worker needs for one run (picklable; the config by path, loaded once per process)."""

    run: int
    seed: int
    values: dict[str, Any]
    config_path: str
    hops: int
    mode: str
    success: dict[str, Any]
    emulator: Any                  # the in-process emulator (hil.sweep.run.run_one's), a class


_BASES: dict[str, Any] = {}


def _base(path: str):
    from hil.config import load_config

    if path not in _BASES:
        _BASES[path] = load_config(path)
    return _BASES[path]


def work(job: Job) -> dict[str, Any]:
    """One run in this process: ``run_one`` with the job's values and seed. A run that raises
    (a bug, not a fault: run_one turns faults into rows) is still a row, its reason the error."""
    import time

    from hil.sweep.run import Success, run_one
    from hil.sweep.spec import resolve

    t0 = time.perf_counter()
    try:
        base = _base(job.config_path)
        row = run_one(base, resolve(base, job.values, job.emulator), seed=job.seed, hops=job.hops, mode=job.mode,
                      success=Success(**job.success), emulator=job.emulator)
    except KeyboardInterrupt:
        raise
    except Exception as e:  # noqa: BLE001 - a row with its reason, never a crash of the sweep
        row = {"ok": False, "reason": f"error: {type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''}",
               "wall_s": time.perf_counter() - t0}
    return {"run": job.run, **row, RSS_KEY: _peak_rss_mb()}


RSS_KEY = "_worker_peak_rss_MB"   # not a column: the caller takes it out (it depends on the worker)


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024   # Linux: kB


def _init_worker() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # (one BLAS thread: importing hil, spawned)


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def run_local(jobs: list[Job], workers: int, on_row: Callable[[dict], None]) -> None:
    """Every job on a pool of ``workers`` processes; ``on_row`` for each row as it comes.
    KeyboardInterrupt: the pending runs are cancelled, the workers terminated, then it raises."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(jobs) or 1)),
                               mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker)
    futures = {pool.submit(work, j): j for j in jobs}
    try:
        for fut in as_completed(futures):
            try:
                row = fut.result()
            except BrokenProcessPool as e:   # a worker died (killed, out of memory): its runs failed
                row = {"run": futures[fut].run, "ok": False, "reason": f"worker process died: {e}", "wall_s": float("nan")}
            on_row(row)
    except BaseException:
        _stop(pool)
        raise
    pool.shutdown(wait=True)


def _stop(pool) -> None:
    """Cancel what has not started and end the workers now (their runs are lost: a run is
    seconds, and what finished is kept)."""
    if hasattr(pool, "terminate_workers"):   # Python 3.14
        pool.terminate_workers()
        return
    procs = list((getattr(pool, "_processes", None) or {}).values())   # shutdown() forgets them
    for p in procs:
        p.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.join(5)


def run_ray(jobs: list[Job], workers: int | None, address: str | None, on_row: Callable[[dict], None]) -> dict:
    """Every job as a Ray task (one CPU each) on a local Ray instance (``workers`` CPUs, loopback
    only, no dashboard, no usage statistics) or the cluster at ``address``. Returns what Ray
    said about itself (version, CPUs)."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")    # nothing leaves the machine
    try:
        import ray
    except ModuleNotFoundError:
        from hil.errors import CommandError

        raise CommandError("--engine ray: Ray is not installed (pip install -e '.[ray]')") from None
    started = not ray.is_initialized()
    if started:
        kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                              "runtime_env": {"env_vars": {"RAY_USAGE_STATS_ENABLED": "0", **ONE_BLAS_THREAD}}}
        if address:
            ray.init(address=address, **kw)
        else:
            ray.init(num_cpus=workers or default_workers(), _node_ip_address="127.0.0.1", **kw)
    info = {"ray": ray.__version__, "cpus": ray.cluster_resources().get("CPU")}
    remote = ray.remote(num_cpus=1, max_retries=0)(work)
    refs = {remote.remote(j): j for j in jobs}
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    row = ray.get(ref)
                except ray.exceptions.RayError as e:   # the worker died: the run failed
                    text = str(e).strip().splitlines()
                    row = {"run": refs[ref].run, "ok": False, "reason": f"ray: {text[0] if text else type(e).__name__}",
                           "wall_s": float("nan")}
                on_row(row)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
    return info


def run(jobs: list[Job], *, engine: str = "local", workers: int | None = None, address: str | None = None,
        on_row: Callable[[dict], None] = lambda row: None) -> dict:
    """Run ``jobs`` on ``engine``; what the engine was (name, workers, Ray's version)."""
    if engine == "local":
        n = workers or default_workers()
        run_local(jobs, n, on_row)
        return {"engine": "local", "workers": n}
    if engine == "ray":
        info = run_ray(jobs, workers, address, on_row)
        return {"engine": "ray", "workers": workers, "address": address, **info}
    raise ValueError(f"unknown engine {engine!r} (engines: {', '.join(ENGINES)})")


def jobs_of(spec) -> list[Job]:
    return [Job(run=t.run, seed=t.seed, values=t.values, config_path=str(Path(spec.config_path).resolve()),
                hops=spec.hops, mode=spec.mode, success=spec.success, emulator=spec.emulator) for t in spec.tasks()]

