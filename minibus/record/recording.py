"""MCAP recordings of a robot's bus: the file format, written and read in one place.

No bus import: :mod:`minibus.record.recorder` feeds a :class:`RecordingWriter` from Zenoh;
``minibus info``, ``play`` and ``replay`` read files with :func:`open_recording`.
One channel per key (topic = the full key), message encoding ``json``, schema encoding
``jsonschema``: the JSON Schema of the key's model in the robot's catalog
(:mod:`minibus.observe.catalog`, built from the attached config; a key it does not know
has no schema). ``log_time`` is the receive time, ``publish_time`` the Zenoh timestamp,
``sequence`` the clock step last ticked. First come the ``minibus`` metadata
(:class:`RunInfo`) and the attachments ``config.json`` and (when the robot started from
one) ``model.npz``; a chunk closes at least every ``flush_every`` s, so after ``kill -9``
every chunk but the last is read with ``recover=True``. Bad files are a UserError.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any, BinaryIO

from minibus.bus import keys as keys_module
from minibus.bus import schemas
from minibus.errors import ConfigError, UserError

FORMAT = "minibus-recording"
FORMAT_VERSION = 1
MAGIC = b"\x89MCAP0\r\n"
CONFIG_ATTACHMENT = "config.json"
MODEL_ATTACHMENT = "model.npz"


def json_schema(model: type[schemas.Message]) -> bytes:
    return json.dumps(model.model_json_schema(), sort_keys=True).encode()


# -- what produced a recording -----------------------------------------------------------


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def config_bytes(raw: dict[str, Any]) -> bytes:
    """The robot config as canonical JSON: what ``config_sha256`` hashes."""
    return json.dumps(raw, sort_keys=True, separators=(",", ":"), default=str).encode()


@dataclass
class RunInfo:
    """What a recording says about the run it comes from (its ``minibus`` metadata)."""

    robot_id: str
    mode: str = "unknown"  #: sim, realtime, or unknown (a recorder not started by ``up``)
    seed: int | None = None
    steps: int | None = None  #: the run's --steps
    dt: float | None = None
    config_sha256: str = ""
    model_sha256: str = ""  #: of the file the dopamine engine started from ("" = none)
    model_path: str = ""
    schema_version: int = schemas.SCHEMA_VERSION
    topics: list[str] = field(default_factory=list)
    exclude: list[str] = field(default_factory=list)
    recorder: str = "record"  #: record (``minibus record``) or up (``minibus up --record``)
    format: str = FORMAT
    format_version: int = FORMAT_VERSION

    def metadata(self) -> dict[str, str]:
        return {k: json.dumps(v) for k, v in asdict(self).items()}

    @classmethod
    def from_metadata(cls, data: dict[str, str]) -> RunInfo:
        values = {}
        for name in cls.__dataclass_fields__:
            if name in data:
                try:
                    values[name] = json.loads(data[name])
                except json.JSONDecodeError:
                    raise UserError(f"recording metadata {name!r} is not JSON") from None
        if "robot_id" not in values:
            raise UserError("recording metadata names no robot")
        return cls(**values)


# -- topic filters -------------------------------------------------------------------------


def selector(robot_id: str, topics: list[str] | None = None, exclude: list[str] | None = None, health: bool = False):
    """A predicate over full keys: under ``mini/<robot>/``, matching one of ``topics``
    (shell patterns relative to the robot prefix, e.g. ``dopamine/*``, ``sensor/*``; all
    when empty) and none of ``exclude``; ``health/*`` only with ``health=True``."""
    prefix = f"{keys_module.ROOT}/{robot_id}/"
    topics = list(topics or [])
    exclude = list(exclude or []) + ([] if health else ["health/*"])

    def keep(key: str) -> bool:
        if not key.startswith(prefix):
            return False
        rel = key[len(prefix) :]
        if topics and not any(fnmatchcase(rel, p) or fnmatchcase(rel, p + "/*") for p in topics):
            return False
        return not any(fnmatchcase(rel, p) or fnmatchcase(rel, p + "/*") for p in exclude)

    return keep


# -- writing ---------------------------------------------------------------------------------


class RecordingWriter:
    """Writes one recording. ``write`` per message, ``close`` at the end (index written).

    Memory stays bounded whatever the length: messages go into the current chunk
    (``chunk_size`` bytes, compressed), which is written out when full or when
    ``flush_every`` seconds have passed; only the chunk index grows (one small entry
    per chunk). A channel's schema is its key's model in ``catalog`` (a
    :class:`~minibus.observe.catalog.Catalog`; default: the catalog of ``config``, or the
    framework's keys alone without one).
    """

    def __init__(
        self,
        path: str | Path,
        info: RunInfo,
        *,
        config: dict[str, Any] | None = None,
        model: bytes | None = None,
        chunk_size: int = 1 << 20,
        flush_every: float = 1.0,
        compression: str = "zstd",
        catalog: Mapping[str, type[schemas.Message]] | None = None,
    ) -> None:
        from mcap.writer import CompressionType, Writer

        from minibus.observe import catalog as catalogs

        self.path = Path(path)
        if catalog is None:
            try:
                catalog = catalogs.catalog_of(config) if config is not None else catalogs.framework(info.robot_id)
            except ConfigError as exc:
                raise UserError(f"{self.path}: the keys of the robot to record: {exc}") from None
        self.catalog = (
            catalog
            if isinstance(catalog, catalogs.Catalog)
            else catalogs.Catalog(keys_module.Keys(info.robot_id), dict(catalog))
        )
        if config is not None:  # the hashes are those of what is attached
            info.config_sha256 = sha256(config_bytes(config))
        if model is not None:
            info.model_sha256 = sha256(model)
        self.info = info
        try:
            self._file: BinaryIO = open(self.path, "wb")
        except OSError as exc:
            raise UserError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType[compression.upper()])
        self._writer.start(profile="", library="minibus")
        now = time.time_ns()
        self._writer.add_metadata("minibus", info.metadata())
        if config is not None:
            self._writer.add_attachment(now, now, CONFIG_ATTACHMENT, "application/json", config_bytes(config))
        if model is not None:
            self._writer.add_attachment(now, now, MODEL_ATTACHMENT, "application/octet-stream", model)
        self._writer.flush()
        self._schemas: dict[type, int] = {}
        self._channels: dict[str, int] = {}
        self.flush_every = flush_every
        self._flushed_at = time.monotonic()
        self._last_log = 0
        self.messages = 0
        self.first_step: int | None = None
        self.last_step: int | None = None
        self.closed = False
        self.observed_mode = ""  #: the mode of the clock's ticks, as the recorder saw them
        self.dropped = 0  #: samples the recorder dropped (set by it before close; in minibus.end)

    def _channel(self, key: str) -> int:
        cid = self._channels.get(key)
        if cid is not None:
            return cid
        model = self.catalog.model_for(key)
        sid = 0
        if model is not None:
            sid = self._schemas.get(model, 0)
            if not sid:
                sid = self._schemas[model] = self._writer.register_schema(
                    name=model.__name__, encoding="jsonschema", data=json_schema(model)
                )
        cid = self._channels[key] = self._writer.register_channel(
            topic=key, message_encoding="json", schema_id=sid, metadata={"model": model.__name__ if model else ""}
        )
        return cid

    def write(self, key: str, data: bytes, log_ns: int, publish_ns: int | None = None, step: int | None = None) -> None:
        log_ns = max(log_ns, self._last_log + 1)  # strictly increasing: the file keeps arrival order
        self._last_log = log_ns
        self._writer.add_message(
            self._channel(key),
            log_time=log_ns,
            data=data,
            publish_time=publish_ns or log_ns,
            sequence=0 if step is None else step,
        )
        self.messages += 1
        if step is not None:
            self.last_step = step
            if self.first_step is None:
                self.first_step = step
        self.maybe_flush()

    def maybe_flush(self) -> None:
        if time.monotonic() - self._flushed_at >= self.flush_every:
            self._writer.flush()
            self._flushed_at = time.monotonic()

    def size(self) -> int:
        try:
            return self._file.tell()
        except (OSError, ValueError):
            return 0

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._writer.add_metadata(
            "minibus.end",
            {
                "messages": str(self.messages),
                "first_step": json.dumps(self.first_step),
                "last_step": json.dumps(self.last_step),
                "mode": self.observed_mode,
                # samples the recorder could not keep (over the
                # payload cap, or beyond its queue's bounds)
                "dropped": str(self.dropped),
            },
        )
        self._writer.finish()
        self._file.close()


# -- reading ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Recorded:
    """One recorded message."""

    key: str
    data: bytes
    log_ns: int
    publish_ns: int
    step: int
    schema: str  #: the model's name ("" for a key without one)

    def json(self) -> Any:
        return json.loads(self.data)


class Recording:
    """A recording opened for reading: its :class:`RunInfo`, attachments and messages.

    A file without its index (the recorder was killed) is refused unless
    ``recover=True``, which reads every complete chunk. A file that is no MCAP, an MCAP
    file that is no Minibus recording, or one with no readable header is a
    :class:`UserError`.
    """

    def __init__(self, path: str | Path, recover: bool = False) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise UserError(
                f"{self.path}: "
                + ("not a regular file (a recording is an .mcap file)" if self.path.exists() else "no such file")
            )
        try:
            with open(self.path, "rb") as f:
                head = f.read(len(MAGIC))
                f.seek(0, 2)
                size = f.tell()
                f.seek(max(0, size - len(MAGIC)))
                tail = f.read()
        except OSError as exc:
            raise UserError(f"{self.path}: cannot read: {exc.strerror or exc}") from None
        if head != MAGIC:
            raise UserError(f"{self.path} is not an MCAP file")
        self.complete = size > 2 * len(MAGIC) and tail == MAGIC
        if not self.complete and not recover:
            raise UserError(
                f"{self.path} is incomplete (no index: the recorder was killed, or the file was cut); "
                "`minibus info --recover` reads its complete chunks"
            )
        self.recover = recover
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        for _record in self._records(stop_at_message=True):
            pass
        if "minibus" not in self.metadata:
            raise UserError(f"{self.path} is an MCAP file but not a Minibus recording (no minibus metadata)")
        self.info = RunInfo.from_metadata(self.metadata["minibus"])
        if self.info.format != FORMAT or self.info.format_version != FORMAT_VERSION:
            raise UserError(
                f"{self.path}: recording format {self.info.format} v{self.info.format_version} "
                f"is not {FORMAT} v{FORMAT_VERSION}"
            )
        self.truncated = False  # set when reading the messages hit a cut record

    def _records(self, stop_at_message: bool = False) -> Iterator[Any]:
        from mcap.exceptions import McapError
        from mcap.records import Attachment, Message, Metadata
        from mcap.stream_reader import StreamReader

        with open(self.path, "rb") as f:
            reader = StreamReader(f, record_size_limit=1 << 30)
            it = reader.records
            while True:
                try:
                    record = next(it)
                except StopIteration:
                    return
                except (McapError, EOFError, ValueError, KeyError, OSError) as exc:
                    if not self.recover and self.complete:
                        raise UserError(f"{self.path} is damaged ({exc.__class__.__name__}: {exc})") from None
                    self.truncated = True
                    return
                except Exception as exc:  # noqa: BLE001 - a corrupt chunk (zstd, lz4, struct): damaged
                    if not self.recover:
                        raise UserError(f"{self.path} is damaged ({exc.__class__.__name__}: {exc})") from None
                    self.truncated = True
                    return
                if isinstance(record, Metadata):
                    self.metadata.setdefault(record.name, dict(record.metadata))
                elif isinstance(record, Attachment):
                    self.attachments.setdefault(record.name, bytes(record.data))
                elif isinstance(record, Message) and stop_at_message:
                    return
                yield record

    def messages(self, keep=None) -> Iterator[Recorded]:
        """Every message in arrival order (``keep(key)`` filters by key)."""
        from mcap.records import Channel, Message, Schema

        schemas_: dict[int, str] = {}
        channels: dict[int, tuple[str, str]] = {}
        for record in self._records():
            if isinstance(record, Schema):
                schemas_[record.id] = record.name
            elif isinstance(record, Channel):
                channels[record.id] = (record.topic, schemas_.get(record.schema_id, ""))
            elif isinstance(record, Message):
                key, schema = channels.get(record.channel_id, ("", ""))
                if keep is not None and not keep(key):
                    continue
                yield Recorded(key, bytes(record.data), record.log_time, record.publish_time, record.sequence, schema)

    def config(self) -> dict[str, Any] | None:
        data = self.attachments.get(CONFIG_ATTACHMENT)
        if data is None:
            return None
        if sha256(data) != self.info.config_sha256:
            raise UserError(f"{self.path}: its config attachment does not match its config hash")
        return json.loads(data)

    def model(self) -> bytes | None:
        data = self.attachments.get(MODEL_ATTACHMENT)
        if data is not None and sha256(data) != self.info.model_sha256:
            raise UserError(f"{self.path}: its model attachment does not match its model hash")
        return data


def open_recording(path: str | Path, recover: bool = False) -> Recording:
    return Recording(path, recover=recover)


# -- info -------------------------------------------------------------------------------------


@dataclass
class TopicStats:
    key: str
    schema: str
    count: int = 0
    bytes: int = 0
    first_ns: int = 0
    last_ns: int = 0

    def rate(self) -> float:
        span = (self.last_ns - self.first_ns) / 1e9
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0


def summarize(rec: Recording) -> dict[str, Any]:
    """What ``minibus info`` shows, as a JSON-ready dict."""
    topics: dict[str, TopicStats] = {}
    first = last = None
    steps: set[int] = set()  # of every message (the recorder's step when it wrote it)
    ticks: set[int] = set()  # of the clock's ticks
    for m in rec.messages():
        st = topics.get(m.key)
        if st is None:
            st = topics[m.key] = TopicStats(m.key, m.schema, first_ns=m.log_ns)
        st.count += 1
        st.bytes += len(m.data)
        st.last_ns = m.log_ns
        first = m.log_ns if first is None else first
        last = m.log_ns
        if m.key.split("/")[2:4] == ["clock", "tick"]:
            ticks.add(m.step)
        steps.add(m.step)
    end = rec.metadata.get("minibus.end", {})
    if ticks:
        steps = ticks
    else:  # ticks not recorded (``record --topics``): the steps the recorder wrote messages in
        try:
            first_step = json.loads(end.get("first_step", "null"))
        except ValueError:
            first_step = None
        if isinstance(first_step, int):  # a message written before any tick has step 0: not a step
            steps = {n for n in steps if n >= first_step}
        elif end:  # no message was written in a step
            steps = set()
    mode = rec.info.mode
    if mode == "unknown" and end.get("mode"):  # a recorder not started by ``up``: the ticks it saw
        mode = end["mode"]
    return {
        "file": str(rec.path),
        "complete": rec.complete and not rec.truncated,
        "robot_id": rec.info.robot_id,
        "mode": mode,
        "seed": rec.info.seed,
        "config_sha256": rec.info.config_sha256,
        "model_sha256": rec.info.model_sha256,
        "duration": ((last - first) / 1e9) if first is not None else 0.0,
        "start_ns": first,
        "steps": len(steps),
        "first_step": min(steps) if steps else None,
        "last_step": max(steps) if steps else None,
        "messages": sum(t.count for t in topics.values()),
        "topics": [
            {"key": t.key, "schema": t.schema, "count": t.count, "bytes": t.bytes, "rate_hz": round(t.rate(), 3)}
            for t in sorted(topics.values(), key=lambda t: t.key)
        ],
        "attachments": sorted(rec.attachments),
    }
