"""Where the chunks run: in this process, in a local process pool, or on a Dask cluster.

Every backend yields ``(chunk, result)`` pairs as chunks complete (in any order); the caller stores
them. Dask (``dask.distributed``) is imported only when a Dask backend is asked for.
"""

from __future__ import annotations

import os
import uuid

from .._validation import integer
from ..errors import ConfigError, ParameterError
from ._work import run_chunk

__all__ = ["run_chunks", "is_dask_client"]


def is_dask_client(obj) -> bool:
    """a ``dask.distributed.Client`` (recognised without importing dask)"""
    return type(obj).__module__.split(".")[0] == "distributed" and hasattr(obj, "submit")


def _check(backend, workers):
    if workers is not None:
        workers = integer("workers", workers, low=1, high=1024)
    if backend == "local" or is_dask_client(backend):
        return workers
    if isinstance(backend, str):
        if "://" not in backend and ":" not in backend:
            raise ParameterError(f"backend must be 'local', a dask.distributed Client or a scheduler address like "
                                 f"'tcp://host:8786', got {backend!r}")
        return workers
    raise ParameterError(f"backend must be 'local', a dask.distributed Client or a scheduler address string, got "
                         f"{type(backend).__name__}")


def run_chunks(chunks, R, *, backend="local", workers=None):
    """run ``chunks`` against the sampled reference ``R``; yields ``(chunk, result)`` as they complete.

    ``backend="local"`` with ``workers`` None or 1: in this process (the compiled batch uses numba's
    threads); ``workers > 1``: a pool of that many processes (spawned, so numba's threads are never
    forked). A ``dask.distributed.Client`` or a scheduler address: one Dask task per chunk, the
    reference scattered once to the workers.
    """
    workers = _check(backend, workers)
    chunks = list(chunks)
    if not chunks:
        return
    if is_dask_client(backend) or (isinstance(backend, str) and backend != "local"):
        yield from _dask(chunks, R, backend)
    elif workers is None or workers == 1:
        for c in chunks:
            yield c, run_chunk(c, R)
    else:
        yield from _processes(chunks, R, workers)


def _processes(chunks, R, workers):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=min(workers, len(chunks)), mp_context=multiprocessing.get_context("spawn")) as ex:
        futures = {ex.submit(run_chunk, c, R): c for c in chunks}
        try:
            for f in as_completed(futures):
                yield futures[f], f.result()
        except BaseException:
            ex.shutdown(wait=False, cancel_futures=True)
            raise


def _dask(chunks, R, backend):
    try:
        from distributed import Client, as_completed
    except ImportError as exc:  # pragma: no cover - dask[distributed] is a declared dependency
        raise ConfigError("the Dask backend needs dask.distributed (pip install 'dask[distributed]')") from exc
    own = not is_dask_client(backend)
    if own:
        try:
            client = Client(backend, timeout=os.environ.get("PIEZOSTAGE_DASK_TIMEOUT", "30s"))
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"cannot connect to the Dask scheduler at {backend!r}: {exc}") from exc
    else:
        client = backend
    futures = {}
    try:
        # hash=False: a new key per study, never one a finished study is releasing
        R_future = client.scatter(R, broadcast=True, hash=False)
        tag = uuid.uuid4().hex[:12]
        for c in chunks:
            f = client.submit(run_chunk, c, R_future, pure=False, key=f"piezostage-chunk-{tag}-p{c.point}-d{c.lo}")
            futures[f.key] = (f, c)
        for f in as_completed([f for f, _ in futures.values()]):
            yield futures[f.key][1], f.result()
    except BaseException:
        client.cancel([f for f, _ in futures.values()])
        raise
    finally:
        if own:
            client.close()
