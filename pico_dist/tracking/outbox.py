"""Logging that outlives its tracking server: an in-process outbox for one MLflow run, and its replay.

What MLflow 3.x does itself (read in mlflow 3.18's source): its client retries each HTTP call
(``MLFLOW_HTTP_REQUEST_MAX_RETRIES`` 7, ``MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR`` 2: minutes; `mlflow.utils.rest_utils`)
in the caller's thread and then raises, which kills a training loop that logs through it. Its async logging
(``synchronous=False``, `mlflow.config.enable_async_logging`, ``MLFLOW_ENABLE_ASYNC_LOGGING``;
``mlflow/utils/async_logging/async_logging_queue.py``) takes the call off the caller's thread but sends each batch
once: a batch that fails is logged as an error and dropped (``AsyncLoggingQueue._log_batch`` stores the exception on
the batch's future), and at exit the queue drains into the same failing calls. Nothing is kept for a server that
comes back, nor written anywhere.

`Outbox` adds that. The training thread appends a record (metrics with the step and timestamp of the call, params,
tags; a dataset input, an artifact file, an image; the run's end) to an in-process queue and returns; one background
thread sends the records in order through `mlflow.MlflowClient` (``log_batch`` with the run id, consecutive
metric/param/tag records merged), and while the server is unreachable it keeps them and probes ``/health`` with
backoff (0.5 s doubling to 5 s), so that one outage costs one failed call of MLflow's retry budget, in that thread.
The run's end (``set_terminated``) is a record too, so it reaches the server after everything logged before it.
`Outbox.close` waits a bounded time (``$PICO_TRACKING_FLUSH_TIMEOUT_S``, default 30 s) for the queue to drain; what is
still queued then is written to ``<spool_dir>/<time>-<run id>-<pid>.jsonl`` (one JSON record a line: ``run_id``,
``tracking_uri``, ``op`` and its fields; images beside it as ``.npy``), with one warning line naming the command that
sends it later: `replay` (``pico-dist tracking replay DIR``).

Sending a record twice adds nothing: MLflow's SQL store drops a metric whose key, step, timestamp and value the run
already has (``SqlAlchemyStore._log_metrics_once``), a param with the same value is accepted again, tags are
overwritten and artifacts replaced. So a batch whose answer was lost is simply sent again, and a file left by a replay
that stopped half way is not sent twice either: `replay` records how many records of a file were sent (``.sent``
beside it) and deletes the file once all were.
"""

from __future__ import annotations

import atexit
import json
import os
import shutil
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pico_dist.tracking.datasets import DUPLICATE_KEY_MARKERS

#: The outbox's folder in a run folder (``<train.output.dir>/tracking-outbox``).
OUTBOX_DIRNAME = "tracking-outbox"
#: How long `Outbox.close` waits for the queue to drain before it writes the rest to disk (seconds).
FLUSH_TIMEOUT_ENV = "PICO_TRACKING_FLUSH_TIMEOUT_S"
DEFAULT_FLUSH_TIMEOUT_S = 30.0
#: The command that sends a written outbox.
REPLAY_COMMAND = "pico-dist tracking replay"
SPOOL_SUFFIX = ".jsonl"
PROGRESS_SUFFIX = ".sent"
#: At most this many metrics (MLflow's limit per log-batch request) and records in one merged send.
MAX_METRICS_PER_SEND = 1000
MAX_RECORDS_PER_SEND = 100
#: How many times a record is sent while the store answers with a duplicate key (`is_duplicate_key`) before it
#: counts as refused.
DUPLICATE_KEY_ATTEMPTS = 5

Record = dict[str, Any]


def warn(message: str) -> None:
    """One warning line on stderr (the command line's ``warning: …``), on a line of its own above a progress bar."""
    from tqdm import tqdm

    tqdm.write(f"warning: {message}", file=sys.stderr)


def default_flush_timeout_s() -> float:
    """``$PICO_TRACKING_FLUSH_TIMEOUT_S`` (seconds >= 0), else `DEFAULT_FLUSH_TIMEOUT_S`."""
    text = os.environ.get(FLUSH_TIMEOUT_ENV, "").strip()
    if not text:
        return DEFAULT_FLUSH_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value >= 0:
        raise ValueError(f"${FLUSH_TIMEOUT_ENV}={text!r}: expected a number of seconds >= 0")
    return value


# ---------------------------------------------------------------------------------------------------- records


def batch_record(
    metrics: Mapping[str, float] | None = None,
    step: int = 0,
    params: Mapping[str, str] | None = None,
    tags: Mapping[str, str] | None = None,
    timestamp_ms: int | None = None,
) -> Record:
    """Metrics (at ``step``, stamped now unless ``timestamp_ms``), params and tags, as one record."""
    ts = int(time.time() * 1000) if timestamp_ms is None else int(timestamp_ms)
    return {
        "op": "batch",
        "metrics": [
            {"key": k, "value": float(v), "step": int(step), "timestamp": ts} for k, v in (metrics or {}).items()
        ],
        "params": {k: str(v) for k, v in (params or {}).items()},
        "tags": {k: str(v) for k, v in (tags or {}).items()},
    }


def group_size(records: Sequence[Record], limit: int = MAX_RECORDS_PER_SEND) -> int:
    """How many of the leading ``records`` go in one send: consecutive metric/param/tag records of one run and URI
    merged (up to `MAX_METRICS_PER_SEND` metrics), any other record alone."""
    first = records[0]
    if first["op"] != "batch":
        return 1
    key = (first.get("run_id"), first.get("tracking_uri"))
    n, metrics = 1, len(first["metrics"])
    for r in records[1:limit]:
        if r["op"] != "batch" or (r.get("run_id"), r.get("tracking_uri")) != key:
            break
        metrics += len(r["metrics"])
        if metrics > MAX_METRICS_PER_SEND:
            break
        n += 1
    return n


def send(client, run_id: str, records: Sequence[Record], base: Path | None = None) -> None:
    """Send ``records`` (one merged batch: `group_size`) to ``run_id`` through ``client`` (an `mlflow.MlflowClient`);
    raises what MLflow raises. ``base``: the folder of a written outbox (its images)."""
    from mlflow.entities import Dataset, DatasetInput, InputTag, Metric, Param, RunTag

    op = records[0]["op"]
    if op == "batch":
        metrics, params, tags = [], {}, {}
        for r in records:
            metrics += [Metric(m["key"], m["value"], m["timestamp"], m["step"]) for m in r["metrics"]]
            params.update(r["params"])
            tags.update(r["tags"])  # the last value of a tag wins, as it would have logged one call after another
        client.log_batch(
            run_id,
            metrics=metrics,
            params=[Param(k, v) for k, v in params.items()],
            tags=[RunTag(k, v) for k, v in tags.items()],
        )
        return
    (r,) = records
    if op == "artifact":
        if not Path(r["path"]).exists():
            raise FileNotFoundError(f"artifact {r['path']} is no longer there")
        client.log_artifact(run_id, r["path"], r.get("artifact_path"))
    elif op == "image":
        image = r["image"] if "image" in r else np.load(Path(base or ".") / r["image_file"])
        client.log_image(run_id, image, key=r["key"], step=r["step"], timestamp=r["timestamp"])
    elif op == "dataset":
        dataset = Dataset(**r["dataset"])
        input_tags = [InputTag(k, v) for k, v in r["tags"].items()]
        client.log_inputs(run_id, datasets=[DatasetInput(dataset, input_tags)])
    elif op == "terminate":
        client.set_terminated(run_id, r["status"], r["end_time"])
    else:
        raise ValueError(f"unknown outbox record {op!r}")


def is_duplicate_key(error: BaseException) -> bool:
    """Whether the store answered that a row it was inserting exists. MLflow's store looks a dataset up, then inserts
    it when absent; two runs logging the same split (``LND/TRAIN``, same digest) at the same moment, as a sweep's
    trials do at start-up, both miss it, and the later insert fails with a duplicate key. Sent again, the store finds
    the committed row and only links it to the run."""
    from mlflow.exceptions import MlflowException

    return isinstance(error, MlflowException) and any(m in str(error) for m in DUPLICATE_KEY_MARKERS)


def is_permanent(error: BaseException) -> bool:
    """Whether sending again cannot help: the server refused the record itself (HTTP 400 or 404 and the like: a param
    logged again with another value, a deleted run) or an artifact file is gone. A connection error, a timeout, a 5xx,
    401/403 (credentials) and 408/429 are worth another try; so is a duplicate-key answer (`is_duplicate_key`)."""
    from mlflow.exceptions import MlflowException

    if isinstance(error, FileNotFoundError):
        return True
    if not isinstance(error, MlflowException) or is_duplicate_key(error):
        return False
    code = error.get_http_status_code()
    return 400 <= code < 500 and code not in (401, 403, 408, 429)


def _one_line(error: BaseException, chars: int = 300) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    return f"{type(error).__name__}: {text[:chars]}"


def _describe(record: Record) -> str:
    op = record["op"]
    if op == "batch":
        return f"{len(record['metrics'])} metrics, {len(record['params'])} params, {len(record['tags'])} tags"
    if op == "artifact":
        return f"artifact {record['path']}"
    if op == "image":
        return f"image {record['key']} at step {record['step']}"
    if op == "dataset":
        return f"dataset {record['dataset'].get('name')}"
    return f"run end ({record.get('status')})"


# ---------------------------------------------------------------------------------------------------- the outbox


class Outbox:
    """The queue and sender thread of one run (module docstring). ``uri``: the tracking URI; ``spool_dir``: where
    `close` writes what it could not send. The ``log_*``/`terminate` calls only append to the queue (the training
    thread never waits on the network); `close` waits up to ``flush_timeout_s`` (default
    `default_flush_timeout_s`) for it to drain.
    ``with Outbox(uri, run_id, folder) as box: box.log(metrics={"loss": 1.0}, step=0)``."""

    def __init__(
        self,
        uri: str,
        run_id: str,
        spool_dir: str | Path,
        flush_timeout_s: float | None = None,
        retry_initial_s: float = 0.5,
        retry_max_s: float = 5.0,
        probe_timeout_s: float = 2.0,
    ):
        from mlflow import MlflowClient

        self.uri, self.run_id, self.spool_dir = uri, run_id, Path(spool_dir).resolve()
        self.flush_timeout_s = default_flush_timeout_s() if flush_timeout_s is None else flush_timeout_s
        self.retry_initial_s, self.retry_max_s, self.probe_timeout_s = retry_initial_s, retry_max_s, probe_timeout_s
        self._client = MlflowClient(uri)
        self._is_server = uri.startswith(("http://", "https://"))
        self._queue: deque[Record] = deque()
        self._cond = threading.Condition()
        self._halt = threading.Event()  # wakes the sender out of its backoff waits when `close` gives up
        self._stop = False  # set by `close`: the sender returns
        self._abandoned = False  # `close` wrote the queue to disk: the sender must not touch it any more
        self._down_since: float | None = None  # monotonic time of the first failed send of an outage
        self._thread = threading.Thread(target=self._run, name="pico-tracking-outbox", daemon=True)
        self._closed = False
        self.sent = 0  # records sent
        self.dropped = 0  # records the server refused (`is_permanent`)
        self.spooled: Path | None = None  # the file `close` wrote, if any

    def start(self) -> Outbox:
        self._thread.start()
        atexit.register(self._at_exit)  # a process that never calls close still writes what it could not send
        return self

    def __enter__(self) -> Outbox:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ the training thread's side: no network

    def put(self, record: Record) -> None:
        """Queue ``record`` (dropped, with a warning, once the outbox is closed)."""
        with self._cond:
            closed = self._closed
            if not closed:
                self._queue.append(record)
                self._cond.notify()
        if closed:
            warn(f"tracking outbox of run {self.run_id} is closed: {_describe(record)} not logged")

    def log(
        self,
        metrics: Mapping[str, float] | None = None,
        step: int = 0,
        params: Mapping[str, str] | None = None,
        tags: Mapping[str, str] | None = None,
    ) -> None:
        """Metrics at ``step`` (stamped now), params and tags (`batch_record`)."""
        if metrics or params or tags:
            self.put(batch_record(metrics, step, params, tags))

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        """The file at ``path`` (as it is when sent) under ``artifact_path``."""
        self.put({"op": "artifact", "path": str(Path(path).resolve()), "artifact_path": artifact_path})

    def log_image(self, image: np.ndarray, key: str, step: int) -> None:
        ts = int(time.time() * 1000)
        self.put({"op": "image", "key": key, "step": int(step), "timestamp": ts, "image": np.array(image)})

    def log_dataset(self, dataset: Mapping[str, Any], tags: Mapping[str, str]) -> None:
        """A dataset input: ``dataset`` the fields of an `mlflow.entities.Dataset` (name, digest, source_type,
        source, schema, profile), ``tags`` its input tags (the context under ``mlflow.data.context``)."""
        self.put({"op": "dataset", "dataset": dict(dataset), "tags": {k: str(v) for k, v in tags.items()}})

    def terminate(self, status: str = "FINISHED") -> None:
        """The run's end, sent after everything queued before it."""
        self.put({"op": "terminate", "status": status, "end_time": int(time.time() * 1000)})

    @property
    def pending(self) -> int:
        """Records queued and not yet sent."""
        with self._cond:
            return len(self._queue)

    # ------------------------------------------------------------------ the sender thread

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                head = [self._queue[i] for i in range(min(len(self._queue), MAX_RECORDS_PER_SEND))]
            n = group_size(head)
            outcome = self._deliver(head[:n])
            with self._cond:
                if self._abandoned or outcome == "stopped":
                    return
                for _ in range(n):
                    self._queue.popleft()
                self._cond.notify_all()

    def _deliver(self, records: list[Record]) -> str:
        """Send ``records`` until it works ("sent"), the server refuses them ("dropped", with a warning) or `close`
        gives up ("stopped")."""
        delay, duplicates = self.retry_initial_s, 0
        while not self._halt.is_set():
            if self._down_since is not None and self._is_server and not self._answers():
                self._halt.wait(delay)
                delay = min(delay * 2, self.retry_max_s)
                continue
            try:
                send(self._client, self.run_id, records)
            except Exception as e:  # noqa: BLE001 - any failure: keep the records (or drop what the server refuses)
                duplicate = is_duplicate_key(e)
                duplicates += duplicate
                if duplicate and duplicates < DUPLICATE_KEY_ATTEMPTS:  # another run's insert: it answers again soon
                    self._halt.wait(self.retry_initial_s * duplicates)
                    continue
                if duplicate or is_permanent(e):  # a duplicate key still after the last attempt, or refused
                    if len(records) > 1:  # find the one refused; send the others
                        outcomes = [self._deliver([r]) for r in records]
                        return "stopped" if "stopped" in outcomes else "sent"
                    self.dropped += 1
                    warn(f"MLflow refused {_describe(records[0])} of run {self.run_id}, not logged: {_one_line(e)}")
                    return "dropped"
                self._went_down(e)
                self._halt.wait(delay)
                delay = min(delay * 2, self.retry_max_s)
                continue
            self._came_back()
            self.sent += len(records)
            return "sent"
        return "stopped"

    def _answers(self) -> bool:
        """The server's health check answers (any status below 500) within ``probe_timeout_s``."""
        import requests

        from pico_dist.tracking import auth

        try:
            health = self.uri.rstrip("/") + "/health"
            r = requests.get(health, auth=auth.request_auth(), verify=auth.tls_verify(), timeout=self.probe_timeout_s)
        except requests.RequestException:
            return False
        return r.status_code < 500

    def _went_down(self, error: BaseException) -> None:
        if self._down_since is None:
            self._down_since = time.monotonic()
            warn(
                f"MLflow tracking store {self.uri} cannot take run {self.run_id}'s logging ({_one_line(error, 160)}); "
                "training goes on, metrics, params and tags wait in this process and are sent when it answers"
            )

    def _came_back(self) -> None:
        if self._down_since is not None:
            gone = time.monotonic() - self._down_since
            self._down_since = None
            warn(f"MLflow tracking store {self.uri} answers again after {gone:.0f} s: sending the queued records")

    # ------------------------------------------------------------------ closing

    def close(self, timeout_s: float | None = None) -> Path | None:
        """Wait up to ``timeout_s`` (default ``flush_timeout_s``) for the queue to drain, stop the sender, and write
        what is left to `spool_dir` (one warning line saying how to replay it). Returns that file, or None when all
        was sent. Closing twice does nothing."""
        with self._cond:
            if self._closed:
                return self.spooled
            self._closed = True
            deadline = time.monotonic() + (self.flush_timeout_s if timeout_s is None else timeout_s)
            while self._queue and self._thread.is_alive() and (left := deadline - time.monotonic()) > 0:
                self._cond.wait(left)
            remaining = list(self._queue)
            self._queue.clear()
            self._abandoned, self._stop = bool(remaining), True
            self._cond.notify_all()
        self._halt.set()
        atexit.unregister(self._at_exit)
        if not remaining:
            self._thread.join(timeout=5)
            return None
        try:
            self.spooled = write_spool(self.spool_dir, self.uri, self.run_id, remaining)
        except OSError as e:
            warn(f"tracking outbox: {len(remaining)} records of run {self.run_id} are lost: cannot write them ({e})")
            return None
        down = "" if self._down_since is None else f", unreachable for {time.monotonic() - self._down_since:.0f} s"
        warn(
            f"MLflow tracking store {self.uri} did not take {len(remaining)} records of run {self.run_id}{down}: "
            f"wrote them to {self.spooled}; send them with: {REPLAY_COMMAND} {self.spool_dir}"
        )
        return self.spooled

    def _at_exit(self) -> None:
        self.close()


def write_spool(folder: Path, uri: str, run_id: str, records: Sequence[Record]) -> Path:
    """``records`` as ``folder/<time>-<run id>-<pid>.jsonl`` (written whole or not at all; images as ``.npy`` in a
    folder of the same name); returns the file."""
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-{run_id}-{os.getpid()}"
    lines = []
    for i, record in enumerate(records):
        line = {"run_id": run_id, "tracking_uri": uri, **record}
        if "image" in line:
            image_file = Path(f"{stem}.images") / f"{i}.npy"
            (folder / image_file.parent).mkdir(exist_ok=True)
            np.save(folder / image_file, line.pop("image"))
            line["image_file"] = str(image_file)
        lines.append(json.dumps(line))
    path = folder / f"{stem}{SPOOL_SUFFIX}"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)
    return path


# ---------------------------------------------------------------------------------------------------- replay


def outbox_folder(path: str | Path) -> Path:
    """The outbox of ``path``: a run folder's `OUTBOX_DIRNAME`, or ``path`` itself when it is an outbox (named so, or
    holding ``*.jsonl`` files). FileNotFoundError when it is neither."""
    p = Path(path)
    if not p.is_dir():
        raise FileNotFoundError(f"{p}: no such folder (pass a run folder or its {OUTBOX_DIRNAME}/)")
    if (p / OUTBOX_DIRNAME).is_dir():
        return p / OUTBOX_DIRNAME
    if p.name == OUTBOX_DIRNAME or any(p.glob(f"*{SPOOL_SUFFIX}")):
        return p
    raise FileNotFoundError(
        f"{p}: no tracking outbox there (no {OUTBOX_DIRNAME}/ and no *{SPOOL_SUFFIX} files); pass the run folder "
        f"(train.output.dir) or its {OUTBOX_DIRNAME}/"
    )


def read_spool(path: Path) -> list[Record]:
    records = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            if not isinstance(record, dict) or not {"run_id", "tracking_uri", "op"} <= record.keys():
                raise ValueError("a record has run_id, tracking_uri and op")
        except ValueError as e:
            raise ValueError(f"{path}:{n}: not a tracking outbox record ({e})") from e
        records.append(record)
    return records


def _progress_file(path: Path) -> Path:
    return path.with_name(path.name + PROGRESS_SUFFIX)


def _read_progress(path: Path) -> int:
    try:
        return int(_progress_file(path).read_text().strip() or 0)
    except (OSError, ValueError):
        return 0


def _write_progress(path: Path, count: int) -> None:
    progress = _progress_file(path)
    tmp = progress.with_name(progress.name + ".tmp")
    tmp.write_text(f"{count}\n")
    os.replace(tmp, progress)


@dataclass
class ReplayReport:
    """What `replay` did: the files it finished, records sent now, records an earlier replay had sent, records the
    server refused, and each run's tracking URI."""

    files: list[Path] = field(default_factory=list)
    sent: int = 0
    already_sent: int = 0
    refused: int = 0
    runs: dict[str, str] = field(default_factory=dict)


def replay(
    path: str | Path,
    tracking_uri: str | None = None,
    check: Callable[[str], None] | None = None,
) -> ReplayReport:
    """Send the outbox files of ``path`` (`outbox_folder`) in the order they were written, each to the tracking URI
    it names (or ``tracking_uri``), and delete each once sent. ``check(uri)`` runs once per URI before its first
    send (`pico_dist.tracking.uri.check_tracking_uri`: a store that does not answer fails in one line).
    A failed send raises `pico_dist.errors.TrackingUnavailable` and keeps the count of records sent (``.sent``
    beside the file), so replaying again sends the rest and nothing twice; a record the server refuses
    (`is_permanent`) is skipped with a warning."""
    from mlflow import MlflowClient

    from pico_dist.errors import TrackingUnavailable

    folder = outbox_folder(path)
    report, clients = ReplayReport(), {}
    for file in sorted(folder.glob(f"*{SPOOL_SUFFIX}")):
        records = read_spool(file)
        done = min(_read_progress(file), len(records))
        report.already_sent += done
        i, refused_before = done, report.refused
        while i < len(records):
            uri, run_id = tracking_uri or records[i]["tracking_uri"], records[i]["run_id"]
            if uri not in clients:
                if check is not None:
                    check(uri)
                clients[uri] = MlflowClient(uri)
            n = group_size(records[i:])
            try:
                _send_replayed(clients[uri], run_id, records[i : i + n], folder, report)
            except Exception as e:  # noqa: BLE001 - any failure: stop, remember how far it got
                raise TrackingUnavailable(
                    f"{file}: sending record {i + 1} of {len(records)} to {uri} failed ({_one_line(e, 200)}); the "
                    f"{i} before it are sent and remembered in {_progress_file(file).name}: replay again to send "
                    "the rest"
                ) from e
            report.runs[run_id] = uri
            i += n
            _write_progress(file, i)
        report.sent += len(records) - done - (report.refused - refused_before)
        file.unlink()
        _progress_file(file).unlink(missing_ok=True)
        shutil.rmtree(folder / f"{file.stem}.images", ignore_errors=True)
        report.files.append(file)
    return report


def _send_replayed(client, run_id: str, records: list[Record], folder: Path, report: ReplayReport) -> None:
    """`send`; a group the server refuses is sent record by record, the refused ones skipped with a warning."""
    try:
        send(client, run_id, records, folder)
    except Exception as e:
        if not is_permanent(e):
            raise
        if len(records) > 1:
            for r in records:
                _send_replayed(client, run_id, [r], folder, report)
            return
        report.refused += 1
        warn(f"MLflow refused {_describe(records[0])} of run {run_id}, skipped: {_one_line(e)}")
