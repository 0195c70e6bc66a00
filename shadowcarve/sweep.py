"""Running a study's independent fits one after another, or as Ray tasks.

The studies (``scripts/validate.py``, ``scripts/run_results.py``,
``scripts/accuracy_vs_time.py``) are lists of independent jobs whose results land in
run folders, so an interrupted sweep resumes by skipping finished folders whichever
way it ran. Sequential is the default and needs nothing; ``--ray auto`` starts (or
joins) a Ray instance on this machine and ``--ray ADDRESS`` joins a cluster, whose
workers must see the repository and its ``runs/`` at the same paths (a shared file
system). Ray is the optional extra ``shadowcarve[ray]``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable, Iterator

from .errors import ShadowcarveError

#: CPUs a Ray task reserves: one fit keeps two cores busy (Dr.Jit's LLVM threads).
CPUS_PER_FIT = 2


def add_ray_argument(parser: argparse.ArgumentParser) -> None:
    """The ``--ray`` option every study takes."""
    parser.add_argument("--ray", metavar="ADDRESS", default=None,
                        help="run the fits as Ray tasks: 'auto' for a Ray on this machine, "
                             "or a cluster's address (needs shadowcarve[ray]; default: one "
                             "after another, no Ray)")
    parser.add_argument("--ray-cpus", type=float, default=CPUS_PER_FIT, metavar="N",
                        help=f"CPUs each Ray task reserves (default {CPUS_PER_FIT})")


def run_jobs(fn: Callable, jobs: Iterable, ray: str | None = None,
             cpus: float = CPUS_PER_FIT) -> Iterator[tuple]:
    """Yield ``(job, fn(job))`` for every job.

    Parameters
    ----------
    fn
        A function of one job; with Ray it runs in a worker process, so it must not
        rely on state of the calling process beyond its arguments and files.
    jobs
        The jobs, in the order a sequential run takes them.
    ray
        None: run them here, in order. ``"auto"``: as tasks of a Ray on this machine
        (started if none is running). Otherwise a Ray cluster's address. Results are
        then yielded as they finish.
    cpus
        CPUs each Ray task reserves.
    """
    jobs = list(jobs)
    if ray is None:
        for job in jobs:
            yield job, fn(job)
        return
    try:
        import ray as ray_module
    except ImportError:
        raise ShadowcarveError("--ray needs Ray: pip install 'shadowcarve[ray]'") from None
    started = not ray_module.is_initialized()
    if started:
        ray_module.init(address=None if ray == "auto" else ray, include_dashboard=False,
                        log_to_driver=False, configure_logging=False)
    try:
        def call(job):  # a plain function (Ray refuses partials and other callables)
            return fn(job)

        task = ray_module.remote(num_cpus=cpus)(call)
        pending = {task.remote(job): job for job in jobs}
        while pending:
            done, _ = ray_module.wait(list(pending), num_returns=1)
            for ref in done:
                yield pending.pop(ref), ray_module.get(ref)
    finally:
        if started:
            ray_module.shutdown()
