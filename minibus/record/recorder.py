"""The recorder: every message of a robot's bus into an MCAP file, never slowing the robot.

Runs in its own process (``minibus record``, or the child ``minibus up --record`` starts)
on a client session of its own, with one stream subscriber on ``mini/<robot>/**``
(:class:`minibus.bus.stream.ChannelReader`): arrival order on that one subscriber is the
order across keys that each message's step rests on. The reader queues raw samples; a
writer thread takes them every 50 ms and encodes the file
(:class:`minibus.record.recording.RecordingWriter`). Nothing is validated or decoded but
the clock's ticks (for the step); keys ``--topics``/``--exclude`` leave out are dropped as
they are taken (ticks are kept).

Bounded: beyond ``max_pending`` samples or ``max_bytes`` of queued payload, newer samples
are dropped and counted (in the progress line and the file's end metadata), and a payload
over ``max_payload`` (``trust.max_payload``) is counted and never copied. SIGINT/SIGTERM
(or ``stop``) undeclares the subscriber, writes what is queued and closes the file.
"""

from __future__ import annotations

import collections
import json
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

import zenoh

from minibus.record.recording import RecordingWriter

_TICK = "/clock/tick/"
_OVERSIZE = ("oversize",)  # what the reader makes of a payload over max_payload


def ntp64_ns(ts: Any) -> int | None:
    """A Zenoh timestamp as nanoseconds since the epoch (``None`` without one)."""
    if ts is None:
        return None
    try:
        return int(ts.get_time_as_ntp64().as_nanos())
    except Exception:  # noqa: BLE001 - an odd timestamp: the receive time stands in
        return None


class BusRecorder:
    """Subscribes to ``mini/<robot>/**`` on ``session`` and feeds ``writer``."""

    def __init__(
        self,
        session: zenoh.Session,
        writer: RecordingWriter,
        robot_id: str,
        keep: Callable[[str], bool],
        *,
        progress: bool = False,
        stream: TextIO | None = None,
        max_pending: int = 200_000,
        max_bytes: int = 256 << 20,
        max_payload: int | None = None,
    ) -> None:
        self.session, self.writer, self.robot_id, self.keep = session, writer, robot_id, keep
        self.progress, self.stream = progress, stream or sys.stderr
        self.max_pending, self.max_bytes, self.max_payload = max_pending, max_bytes, max_payload
        self.oversize = 0  #: payloads over max_payload, not recorded (also counted in dropped)
        self._bytes = 0  # payload bytes queued (the reader adds, the writer takes away)
        self._bytes_lock = threading.Lock()
        self.batch_every = 0.05  # s between the writer's rounds
        self.dropped = 0
        self.step: int | None = None
        self._queue: collections.deque = collections.deque()
        self._wake = threading.Event()
        self._stopping = False
        self._reader = None
        self._thread: threading.Thread | None = None
        self._shown = 0.0
        self.error: BaseException | None = None

    def _convert(self, sample) -> tuple | None:  # the reader thread, as the sample is taken from Zenoh's channel
        key, payload = str(sample.key_expr), sample.payload
        if self.max_payload is not None and len(payload) > self.max_payload:
            return _OVERSIZE  # over the robot's cap: not copied out of Zenoh
        if _TICK not in key and not self.keep(key):
            return None  # not selected: dropped here, not after it took room in the queue
        return key, payload.to_bytes(), time.time_ns(), sample.timestamp

    def _take(self, batch: list) -> None:  # the reader thread: quick, never blocks
        kept = [entry for entry in batch if entry is not None and entry is not _OVERSIZE]
        over = sum(1 for entry in batch if entry is _OVERSIZE)
        if over:
            self.oversize += over
            self.dropped += over
        room = self.max_pending - len(self._queue)
        budget = self.max_bytes - self._bytes
        fits = []
        for entry in kept:  # each sample that fits, in order; one that does not is dropped and counted
            n = len(entry[1])
            if len(fits) < room and n <= budget:
                fits.append(entry)
                budget -= n
            else:
                self.dropped += 1
        with self._bytes_lock:  # the writer may have taken some meanwhile: add, do not overwrite
            self._bytes += sum(len(e[1]) for e in fits)
        self._queue.extend(fits)

    def start(self) -> None:
        from minibus.bus.stream import ChannelReader
        from minibus.log import get_logger

        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()
        self._reader = ChannelReader(
            self.session,
            f"mini/{self.robot_id}/**",
            self._convert,
            self._take,
            log=get_logger(robot_id=self.robot_id),
            name="recorder",
        )
        # a round trip to the router: the subscription is in place when start returns
        list(self.session.liveliness().get(f"mini/{self.robot_id}/alive/__recorder_sync__", timeout=1.0))

    def _write(self, key: str, data: bytes, log_ns: int, ts) -> None:
        tick = key.find(_TICK)
        if tick >= 0:
            try:
                tick = json.loads(data)
                self.step = int(tick["step"])
                self.writer.observed_mode = str(tick.get("mode", ""))
            except (ValueError, KeyError, TypeError):
                pass
        if self.keep(key):
            self.writer.write(key, data, log_ns, ntp64_ns(ts), self.step)

    def _run(self) -> None:
        queue = self._queue
        try:
            while True:
                taken = 0
                while queue:
                    entry = queue.popleft()
                    taken += len(entry[1])
                    self._write(*entry)
                if taken:
                    with self._bytes_lock:
                        self._bytes -= taken
                if self.progress:
                    self.show()
                if self._stopping and not queue:
                    return
                # batches, not a wake-up per sample: the writer takes the CPU 20 times a
                # second at most, and never contends with the receiving thread per message
                self._wake.wait(self.batch_every)
                self.writer.maybe_flush()
        except BaseException as exc:  # noqa: BLE001 - reported by stop()
            self.error = exc

    def show(self, final: bool = False) -> None:
        now = time.monotonic()
        if not final and now - self._shown < 0.5:
            return
        self._shown = now
        w = self.writer
        step = "-" if w.last_step is None else w.last_step
        drop = f", {self.dropped} dropped" if self.dropped else ""
        self.stream.write(
            f"\rminibus: recording {w.path}: {w.messages} messages, step {step}, "
            f"{w.size() / 2**20:.1f} MiB{drop}" + ("\n" if final else "")
        )
        self.stream.flush()

    def stop(self) -> None:
        if self._reader is not None:  # undeclares; what Zenoh had delivered is queued first
            self._reader.close(2.0)
            self._reader = None
        self._stopping = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join()
        self.writer.dropped = self.dropped
        if self.dropped:
            from minibus.log import get_logger

            get_logger(robot_id=self.robot_id).warning(
                "recording_dropped",
                dropped=self.dropped,
                oversize=self.oversize,
                path=str(self.writer.path),
                hint="over trust.max_payload, or the writer fell behind its bounds",
            )
        self.writer.close()
        if self.progress:
            self.show(final=True)
        if self.error is not None:
            raise self.error


def run_recorder(
    open_session: Callable[[], zenoh.Session],
    make_writer: Callable[[], RecordingWriter],
    robot_id: str,
    keep: Callable[[str], bool],
    *,
    progress: bool,
    ready: Callable[[], None] | None = None,
    stop: threading.Event | None = None,
    duration: float | None = None,
    max_payload: int | None = None,
) -> RecordingWriter:
    """Record until SIGINT/SIGTERM, ``stop`` or ``duration`` seconds; returns the closed writer
    (payloads over ``max_payload`` bytes are counted, not recorded)."""
    stop = stop or threading.Event()
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda *_: stop.set())
    session = open_session()
    writer = None
    try:
        writer = make_writer()
        recorder = BusRecorder(session, writer, robot_id, keep, progress=progress, max_payload=max_payload)
        recorder.start()
        if ready is not None:
            ready()
        stop.wait(duration)
        recorder.stop()
    finally:
        if writer is not None and not writer.closed:
            writer.close()
        session.close()
        for sig, handler in old.items():
            signal.signal(sig, handler)
    return writer


# -- the recorder's own process (``minibus record``, ``minibus up --record``) --------------


def record(
    spec: dict[str, Any], ready: Callable[[], None] | None = None, stop: threading.Event | None = None
) -> RecordingWriter:
    """Record with the settings of ``spec`` (JSON-ready, so a spawned child can take it):
    ``bus`` (:class:`~minibus.bus.BusSettings` fields), ``robot_id``, ``out``, ``info``
    (:class:`~minibus.record.recording.RunInfo` fields), ``config`` (raw), ``model`` (path or
    None), ``topics``, ``exclude``, ``health``, ``progress``, ``duration``, ``chunk_size``,
    ``flush_every``."""
    from pathlib import Path

    from minibus.bus import BusSettings, open_session
    from minibus.record.recording import RunInfo, selector

    settings = BusSettings.model_validate(spec["bus"])
    info = RunInfo(**spec["info"])
    model = Path(spec["model"]).read_bytes() if spec.get("model") else None
    keep = selector(spec["robot_id"], spec.get("topics"), spec.get("exclude"), spec.get("health", False))
    writer = run_recorder(
        lambda: open_session(settings),
        lambda: RecordingWriter(
            spec["out"],
            info,
            config=spec.get("config"),
            model=model,
            chunk_size=spec.get("chunk_size", 1 << 20),
            flush_every=spec.get("flush_every", 1.0),
        ),
        spec["robot_id"],
        keep,
        progress=spec.get("progress", False),
        ready=ready,
        stop=stop,
        duration=spec.get("duration"),
        max_payload=_max_payload(spec.get("config")),
    )
    steps = f", steps {writer.first_step}-{writer.last_step}" if writer.last_step is not None else ""
    steps += (
        (
            f"; {writer.dropped} dropped (over trust.max_payload, or beyond the queue's bounds; "
            "the file's minibus.end metadata says so too)"
        )
        if writer.dropped
        else ""
    )
    if not spec.get("quiet"):
        print(
            f"minibus: recorded {writer.messages} messages{steps} to {writer.path} "
            f"({writer.path.stat().st_size / 2**20:.2f} MiB)",
            file=sys.stderr,
            flush=True,
        )
    return writer


def _max_payload(raw: dict[str, Any] | None) -> int:
    """The robot's ``trust.max_payload`` (what every service refuses undecoded)."""
    from minibus.bus.trust import TrustSettings

    trust = (raw or {}).get("trust") or {}
    try:
        return TrustSettings.model_validate(trust).max_payload
    except ValueError:  # checked where the config was loaded; the default then
        return TrustSettings().max_payload


def child_main(spec: dict[str, Any], ready) -> None:
    """Target of the recorder process ``minibus up --record`` spawns (``ready``: an
    ``multiprocessing.Event`` set once the subscription is in place)."""
    from minibus.errors import UserError
    from minibus.run.runner import _die_with_parent

    _die_with_parent()
    try:
        record(spec, ready=ready.set)
    except UserError as exc:
        print(f"minibus: error: {exc}", file=sys.stderr)
        sys.exit(2)


class RecorderProcess:
    """The recorder of ``minibus up --record``: a child process of its own (so it never
    takes the clock's CPU), started once the embedded router is up and in place before
    the clock's first tick (:meth:`start` is the supervisor's ``before_clock`` hook),
    stopped (SIGTERM: the file is closed with its index) after the robot has stopped."""

    def __init__(
        self,
        out: str,
        config,
        raw: dict[str, Any],
        *,
        sim: bool,
        steps: int | None,
        seed: int,
        model=None,
        ready_timeout: float = 60.0,
    ) -> None:
        from dataclasses import asdict

        from minibus.record.recording import RunInfo, config_bytes, sha256

        model_bytes = model.read_bytes() if model is not None else None
        info = RunInfo(
            robot_id=config.robot_id,
            mode="sim" if sim else "realtime",
            seed=seed,
            steps=steps,
            dt=config.clock.dt,
            config_sha256=sha256(config_bytes(raw)),
            model_sha256=sha256(model_bytes) if model_bytes is not None else "",
            model_path=str(model or ""),
            recorder="up",
        )
        bus = config.bus
        connect = bus.connect_endpoints()
        self.spec = {
            "bus": {
                "mode": "client" if bus.mode != "peer" else "peer",
                "connect": connect,
                "listen": [],
                "multicast_scouting": bus.multicast_scouting,
                "zenoh": bus.zenoh,
            },
            "robot_id": config.robot_id,
            "out": str(out),
            "info": asdict(info),
            "config": raw,
            "model": str(model) if model is not None else None,
            "progress": sys.stderr.isatty(),
        }
        if bus.mode == "peer":
            self.spec["bus"]["mode"] = "client"
            self.spec["bus"]["connect"] = list(bus.connect) or list(bus.listen)
        self.ready_timeout = ready_timeout
        self.process = None

    async def start(self, _supervisor=None) -> None:
        import multiprocessing as mp

        from minibus.bus import waiting
        from minibus.errors import UserError

        ctx = mp.get_context("spawn")
        ready = ctx.Event()
        self.process = ctx.Process(target=child_main, args=(self.spec, ready), name="minibus-recorder")
        self.process.start()
        started = await waiting.until(
            lambda: ready.is_set() or self.process.exitcode is not None, self.ready_timeout, interval=0.05
        )
        if not (started and ready.is_set()):
            raise UserError(f"the recorder of {self.spec['out']} did not start (see the error above)")

    def stop(self, timeout: float = 60.0) -> None:
        proc = self.process
        if proc is None:
            return
        if proc.exitcode is None:
            proc.terminate()
            proc.join(timeout)
        if proc.exitcode is None:
            proc.kill()
            proc.join(5)
