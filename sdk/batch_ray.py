"""The Ray engine of :mod:`sdk.batch` (``pip install luiviton[ray]``).

Every graph node is one Ray task of one CPU, single-threaded (``THREAD_ENV``), so Ray's CPU
accounting is honest. A node task returns two objects: its value (garments, fits, colliders:
the large arrays, left in the object store and handed to the pair tasks that depend on them,
never re-read) and a small meta (stage log, events) that the driver collects as tasks finish.
A task whose worker dies is re-run up to ``max_retries`` times by Ray; the attempt logs under
the job's state folder count the retries for the summary.
"""
from __future__ import annotations

import os
import time

from .batch import THREAD_ENV, Failed, crashed_meta, execute
from .errors import OptionsError


def ray_init_kwargs(address: str | None = None, workers: int | None = None) -> dict:
    """Arguments of ``ray.init``: join ``address``, or start a local instance with ``workers``
    CPUs (default: all cores) whose workers import this very ``sdk`` package."""
    env = dict(THREAD_ENV)
    kw = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    if address is None:
        here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env["PYTHONPATH"] = os.pathsep.join([here] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
        kw["num_cpus"] = workers or os.cpu_count()
    else:
        kw["address"] = address
    kw["runtime_env"] = {"env_vars": env}
    return kw


START_ATTEMPTS = 3  # a local Ray instance that does not come up in time is started again


def init_ray(address: str | None = None, workers: int | None = None):
    """Start a local Ray instance (or join ``address``) as the batch engine does; returns ``ray``."""
    ray = _ray()
    if address is None:
        # Ray renices its workers (+15) by default: a local job's tasks run at the driver's priority
        os.environ.setdefault("RAY_worker_niceness", "0")
    for attempt in range(START_ATTEMPTS):
        t0 = time.time()
        try:
            ray.init(**ray_init_kwargs(address, workers))
            return ray
        except ConnectionError as e:
            raise OptionsError(f"address {address}: no Ray cluster reachable ({e})") from None
        except Exception as e:   # a local raylet that missed Ray's 30 s start-up window (a busy machine)
            ray.shutdown()
            _end_children_since(t0)
            if address is not None or "timed out during startup" not in str(e) or attempt == START_ATTEMPTS - 1:
                raise
    return ray


def _end_children_since(t0: float) -> None:
    """Terminate the Ray processes this process started since ``t0`` (a failed start leaves its
    GCS, dashboard and monitors running)."""
    import psutil   # the copy Ray bundles (importable once ray is)

    for c in psutil.Process().children(recursive=True):
        try:
            if c.create_time() >= t0 - 1 and "ray" in " ".join(c.cmdline()):
                c.terminate()
        except psutil.Error:
            pass


def _ray():
    try:
        import ray
    except ImportError:
        raise OptionsError("engine 'ray' needs Ray: pip install 'luiviton[ray]' (ray==2.60.0)") from None
    return ray


def run_ray(nodes: list, ctx, address: str | None = None, workers: int | None = None,
            max_retries: int = 2, on_meta=None) -> dict:
    """Submit the graph (parents first) and collect every node's meta as it finishes.

    Joins a running Ray instance of this process if there is one (tests, notebooks), else
    starts or joins one as :func:`ray_init_kwargs` says and shuts it down at the end.
    """
    ray = _ray()
    on_meta = on_meta or (lambda m: None)
    own = not ray.is_initialized()
    if own:
        init_ray(address, workers)
    try:
        task = ray.remote(execute).options(num_cpus=1, num_returns=2, max_retries=max_retries,
                                           retry_exceptions=False)
        values, meta_refs = {}, {}
        for n in nodes:
            values[n.id], meta_refs[n.id] = task.remote(n, ctx, *(values[d] for d in n.deps))
        by_ref = {meta_refs[n.id]: n for n in nodes}
        metas, pending = {}, list(by_ref)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            n = by_ref[done[0]]
            try:
                metas[n.id] = ray.get(done[0])
            except Exception as e:   # retries exhausted: worker died, out of memory, parent lost
                metas[n.id] = crashed_meta(n, Failed(type(e).__name__, str(e).splitlines()[0][:300], n.id))
            on_meta(metas[n.id])
        return metas
    finally:
        if own:
            ray.shutdown()
