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
import json
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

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


def fit_in_process(argv: list[str], run: Path, want: dict, cwd: Path) -> dict | None:
    """``shadowcarve fit ARGV --out RUN`` in a process of its own (so its time and peak
    memory are its own), or the finished run's metrics when ``run`` was already fitted
    with the same ``want`` (recorded beside them in ``sweep_stamp.json``).

    Returns the run's ``metrics.json`` with ``process_s`` added, or None (after one line
    on stderr) when the fit failed.
    """
    run = Path(run)
    done, stamp = run / "metrics.json", run / "sweep_stamp.json"
    if done.is_file() and stamp.is_file() and json.loads(stamp.read_text()) == want:
        return json.loads(done.read_text())
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "shadowcarve", "fit", *argv, "--out", str(run)],
                          capture_output=True, text=True, check=False, cwd=cwd)
    if proc.returncode != 0:
        last = proc.stderr.strip().splitlines()[-1:] or ["(no message)"]
        print(f"{run.name}: failed: {last[0]}", file=sys.stderr)
        return None
    metrics = json.loads(done.read_text())
    metrics["process_s"] = time.perf_counter() - start
    done.write_text(json.dumps(metrics, indent=1))
    stamp.write_text(json.dumps(want))
    return metrics
