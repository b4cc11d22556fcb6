"""``minibus replay FILE [--verify]``: re-run a recorded robot from the recording's inputs.

The robot of the recording's own config (its ``config.json`` attachment, checked
against its hash) runs lock-stepped (``--sim``) for the recorded number of steps, with
the recorded seed and the model it started from (its ``model.npz`` attachment, or
``--model`` with the same content hash), on an embedded router on a free loopback port;
the recording's inputs come in step by step (:mod:`minibus.record.replay`). ``--verify``
compares every decision, dopamine and homeostasis message with the recording: exit 0
when all are identical, else the first step and key that differ and exit 1.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

from minibus.bus.schemas import SCHEMA_VERSION
from minibus.config.runtime import read_yaml
from minibus.config.spec import parse_runtime, vocabulary_of
from minibus.errors import UserError
from minibus.log import configure
from minibus.record.recording import config_bytes, open_recording, sha256
from minibus.record.replay import Outputs, compare, is_compared, replay_config
from minibus.run import loop as event_loop


def register(sub) -> None:
    p = sub.add_parser(
        "replay",
        help="re-run a recorded robot from its inputs; --verify diffs every decision",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument(
        "--verify",
        action="store_true",
        help="compare decisions, dopamine and homeostasis step by step (exit 1 at the first difference)",
    )
    p.add_argument("--model", default=None, help="the model file the recording names (default: its attachment)")
    p.add_argument("--config", default=None, help="a robot config that must be the recording's (by content hash)")
    p.add_argument("--robot", default=None, metavar="ID", help="the robot the recording must be of")
    p.add_argument("--out", default=None, metavar="OUT.mcap", help="keep the re-run's own recording here")
    p.add_argument("--endpoint", default=None, help="the replay's embedded router (default: a free loopback port)")
    p.set_defaults(func=run)


def _free_endpoint() -> str:
    """A loopback endpoint on a port that was free a moment ago: a replay never meets a
    robot that runs on this machine."""
    from minibus.run.endpoints import free_port

    return f"tcp/127.0.0.1:{free_port()}"


def check(args, rec) -> tuple[dict, bytes | None, int]:
    """The recording's config, model and step count, after every check a user can fail."""
    info = rec.info
    if info.schema_version != SCHEMA_VERSION:
        raise UserError(
            f"{args.file} was recorded with message schema version {info.schema_version}; "
            f"this Minibus speaks version {SCHEMA_VERSION}"
        )
    if args.robot is not None and args.robot != info.robot_id:
        raise UserError(f"{args.file} is a recording of robot {info.robot_id!r}, not {args.robot!r}")
    raw = rec.config()
    if raw is None:
        raise UserError(f"{args.file} has no config attachment (record with `minibus up --record`)")
    if args.config is not None:
        given = read_yaml(args.config)
        if sha256(config_bytes(given)) != info.config_sha256:
            rid = given.get("robot_id")
            what = (
                f"robot {rid!r}, not {info.robot_id!r}"
                if rid and rid != info.robot_id
                else "another version of the config"
            )
            raise UserError(
                f"{args.file} was recorded with {what} (config sha256 {info.config_sha256[:12]}, "
                f"{args.config} has {sha256(config_bytes(given))[:12]})"
            )
    if raw.get("robot_id", "mini") != info.robot_id:
        raise UserError(
            f"{args.file}: its config is of robot {raw.get('robot_id')!r}, its messages of {info.robot_id!r}"
        )
    model = None
    if args.model is not None:
        try:
            model = Path(args.model).read_bytes()
        except OSError as exc:
            raise UserError(f"--model {args.model}: {exc.strerror or exc}") from None
        if not info.model_sha256:
            raise UserError(f"{args.file}: its robot started from no model; leave out --model")
        if sha256(model) != info.model_sha256:
            raise UserError(
                f"--model {args.model} is not the model {args.file} names (sha256 "
                f"{sha256(model)[:12]}, recorded {info.model_sha256[:12]})"
            )
    elif info.model_sha256:
        model = rec.model()
        if model is None:
            raise UserError(
                f"{args.file} names a model (sha256 {info.model_sha256[:12]}) it does not hold; pass it with --model"
            )
    ticks = [m.step for m in rec.messages(lambda k: k.split("/")[2:4] == ["clock", "tick"])]
    if not ticks:
        raise UserError(f"{args.file} holds no clock tick: nothing to replay")
    return raw, model, max(ticks) + 1


def run(args) -> int:
    rec = open_recording(args.file)
    raw, model, steps = check(args, rec)
    mode = rec.info.mode if rec.info.mode != "unknown" else rec.metadata.get("minibus.end", {}).get("mode", "unknown")
    seed = rec.info.seed if rec.info.seed is not None else 0
    if args.out is not None:
        from minibus.cli.record import check_out

        check_out(args.out, "--out")
    endpoint = args.endpoint or _free_endpoint()
    work = Path(tempfile.mkdtemp(prefix="minibus-replay-"))
    try:
        model_path = None
        if model is not None:
            model_path = work / "model.npz"
            model_path.write_bytes(model)
        replay_raw = replay_config(raw, str(Path(args.file).resolve()), endpoint)
        out = Path(args.out) if args.out else work / "replay.mcap"
        code = _run(replay_raw, steps, seed, model_path, work / "state", out)
        if code != 0:
            raise UserError(f"the replay's robot failed (exit {code}; see above)")
        if not args.verify:
            print(
                f"minibus: replayed {steps} steps of {args.file}" + (f" into {args.out}" if args.out else ""),
                file=sys.stderr,
            )
            return 0
        recorded = Outputs.of(rec.messages(is_compared), last_step=steps - 1)
        replayed = Outputs.of(open_recording(out).messages(is_compared), last_step=steps - 1)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if mode == "realtime":
        print(
            f"minibus: {args.file} is a real-time recording, replayed step by step: its "
            f"{len(recorded.preview_decisions)} preview decision(s) made between steps (on a stimulus, before "
            "the next step) are real-time only: a lock-stepped replay cannot make them, and they are not compared",
            file=sys.stderr,
        )
    diff = compare(recorded, replayed)
    if diff is None:
        print(
            f"minibus: replay of {args.file} verified: {steps} steps, {recorded.count} decision, dopamine "
            f"and homeostasis messages identical"
        )
        return 0
    before = [(st, a) for st, a in recorded.preview_decisions if st <= diff.step]
    why = (
        (
            f" (after the real-time preview decision of step {before[-1][0]}: {before[-1][1] or 'idle'}, "
            "which a lock-stepped replay cannot make)"
        )
        if before
        else ""
    )
    print(f"minibus: replay of {args.file} differs at {diff}{why}")
    return 1


def _run(raw: dict, steps: int, seed: int, model: Path | None, state: Path, out: Path) -> int:
    from minibus.record.recorder import RecorderProcess
    from minibus.run.supervisor import Supervisor

    config = parse_runtime(raw, "the recording's config")
    vocabulary_of(raw)
    configure("warning")
    state.mkdir(parents=True, exist_ok=True)
    recorder = RecorderProcess(str(out), config, raw, sim=True, steps=steps, seed=seed, model=model)
    recorder.spec.update(progress=False, quiet=True)
    from minibus.config.spec import spec_of

    sup = Supervisor(
        spec_of(raw).with_runtime(config),
        sim=True,
        steps=steps,
        log_level="warning",
        seed=seed,
        run={"state_dir": str(state), "model": str(model) if model else None},
        before_clock=recorder.start,
    )
    try:
        code = event_loop.run(sup.run())
    finally:
        recorder.stop()
    if sup.error:
        print(f"minibus: error: {sup.error}", file=sys.stderr)
    return code
