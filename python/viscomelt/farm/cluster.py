"""A wedge on a Dask ``distributed`` cluster: one simulate task per row, then one surface task per chunk of
frames depending on it (:mod:`viscomelt.farm.tasks`).

A task whose worker dies is run again by the scheduler on another worker (up to Dask's
``distributed.scheduler.allowed-failures``, 3 by default); a simulate task run again resumes from its
checkpoint. A task that raises fails its row (and that row's later tasks) alone: the other rows finish, and
the report gives the failed row's error.
"""

from __future__ import annotations

import json
import os
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from . import tasks
from .wedge import PreparedRow, Wedge


@dataclass
class RowReport:
    """How one row went."""

    name: str
    status: str
    error: str | None = None
    cache: str | None = None
    frames: int = 0
    surfaced: list[int] = field(default_factory=list)
    resumed_from: int | None = None
    simulate_seconds: float | None = None
    surface_seconds: float = 0.0


@dataclass
class WedgeReport:
    """How the wedge went: one entry per row, and the wall time."""

    rows: list[RowReport]
    wall_seconds: float

    @property
    def failed(self) -> list[RowReport]:
        return [r for r in self.rows if r.status != "done"]

    def to_json(self) -> str:
        return json.dumps({"rows": [asdict(r) for r in self.rows], "wall_seconds": self.wall_seconds})

    def table(self) -> str:
        lines = []
        for r in self.rows:
            if r.status == "done":
                resumed = f", resumed after frame {r.resumed_from}" if r.resumed_from else ""
                lines.append(f"{r.name}: done, {r.frames} frames simulated ({r.simulate_seconds:.1f} s{resumed}), {len(r.surfaced)} surfaced ({r.surface_seconds:.1f} s in tasks) -> {r.cache}")
            else:
                lines.append(f"{r.name}: FAILED: {r.error}")
        lines.append(f"{len(self.rows) - len(self.failed)} of {len(self.rows)} rows done in {self.wall_seconds:.1f} s")
        return "\n".join(lines)


def local_cluster(workers: int, threads: int | None = None) -> Any:
    """A ``distributed.LocalCluster`` of `workers` worker processes, one task at a time each, on loopback;
    each worker's solver gets `threads` threads (default: the cores shared out among the workers)."""
    from distributed import LocalCluster

    cores = os.cpu_count() or 1
    threads = threads or max(1, cores // workers)
    return LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        env={"RAYON_NUM_THREADS": str(threads)},
    )


TasksByKey = dict[str, tuple[str, tuple[int, int] | None]]


def submit(client: Any, prepared: list[PreparedRow]) -> tuple[list[Any], TasksByKey]:
    """Submits every good row's tasks; returns the futures and, by key, each task's row and chunk
    (``None`` for the simulate task)."""
    token = uuid.uuid4().hex[:8]
    futures: list[Any] = []
    tasks_by_key: TasksByKey = {}
    for row in prepared:
        if row.error is not None:
            continue
        simulated = client.submit(tasks.simulate, row.name, str(row.scene), key=f"simulate-{row.name}-{token}", pure=False)
        futures.append(simulated)
        tasks_by_key[simulated.key] = (row.name, None)
        for first, last in row.chunks:
            chunk = client.submit(tasks.surface, row.name, str(row.scene), str(row.cache), first, last, simulated, key=f"surface-{row.name}-{first}-{last}-{token}", pure=False)
            futures.append(chunk)
            tasks_by_key[chunk.key] = (row.name, (first, last))
    return futures, tasks_by_key


def run_wedge(wedge: Wedge, client: Any = None, *, workers: int | None = None, progress: Callable[[str], None] | None = None) -> WedgeReport:
    """Runs `wedge` on `client` (a ``distributed.Client``), or on a local cluster of `workers` worker
    processes (default: one per core) started and stopped here. `progress` gets one line per event
    (default: printed to stderr)."""
    from distributed import Client, as_completed

    say = progress or (lambda line: print(line, file=sys.stderr, flush=True))
    started = time.perf_counter()
    prepared = wedge.prepare()
    for row in prepared:
        if row.error:
            say(f"{row.name}: not run: {row.error}")
    cluster = None
    if client is None:
        cluster = local_cluster(workers or os.cpu_count() or 1)
        client = Client(cluster)
    try:
        last_frame: dict[str, int] = {}

        def on_event(event: Any) -> None:
            _, message = event
            if message.get("frame", 0) > last_frame.get(message["task"], 0):
                last_frame[message["task"]] = message["frame"]
                say(f"  {message['task']}: {message['frame']}/{message['frames']}")

        client.subscribe_topic(tasks.PROGRESS_TOPIC, on_event)
        futures, tasks_by_key = submit(client, prepared)
        total = len(futures)
        completed = as_completed(futures, with_results=True, raise_errors=False)
        # From here only `completed` holds the futures, and each is let go once its outcome is in: a
        # result lost with a worker afterwards is not computed again for nobody.
        futures.clear()
        outcomes: dict[str, tuple[bool, Any]] = {}
        for done, (future, result) in enumerate(completed, start=1):
            ok = future.status == "finished"
            outcome = result if ok else future.exception()
            outcomes[future.key] = (ok, outcome)
            say(f"[{done}/{total}] {future.key.rsplit('-', 1)[0]}: {'done' if ok else f'failed ({describe(outcome)})'}")
            del future, result, outcome
        rows = [report(row, outcomes, tasks_by_key) for row in prepared]
    finally:
        client.unsubscribe_topic(tasks.PROGRESS_TOPIC)
        if cluster is not None:
            client.close()
            cluster.close()
    return WedgeReport(rows=rows, wall_seconds=time.perf_counter() - started)


def report(row: PreparedRow, outcomes: dict[str, tuple[bool, Any]], tasks_by_key: TasksByKey) -> RowReport:
    if row.error is not None:
        return RowReport(row.name, "failed", error=row.error)
    mine = {chunk: outcomes[key] for key, (name, chunk) in tasks_by_key.items() if name == row.name}
    ok, simulated = mine[None]
    chunks = {chunk: outcome for chunk, outcome in mine.items() if chunk is not None}
    if not ok:
        return RowReport(row.name, "failed", error=f"simulate: {describe(simulated)}", cache=str(row.cache))
    out = RowReport(row.name, "done", cache=simulated["cache"], frames=simulated["frames"], resumed_from=simulated["resumed_from"], simulate_seconds=simulated["wall_seconds"])
    for (first, last), (ok, chunk) in sorted(chunks.items()):
        if not ok:
            out.status = "failed"
            out.error = f"surface {first}-{last}: {describe(chunk)}"
            continue
        out.surfaced.extend(chunk["frames"])
        out.surface_seconds += chunk["wall_seconds"]
    out.surfaced.sort()
    return out


def describe(error: BaseException | None) -> str:
    return f"{type(error).__name__}: {error}" if error is not None else "unknown error"
