"""``minibus pub``: inject a stimulus, user feedback, a raw sensor reading or any message.

Every message is validated (schema, ranges and the config's vocabulary) before it leaves;
``raw --unchecked`` sends the text as it is, to test how services cope with bad input.
"""

from __future__ import annotations

import json
import time

from pydantic import ValidationError

from minibus.bus import Bus, open_session
from minibus.bus import schemas as s
from minibus.bus.secdir import OPERATOR
from minibus.cli.common import add_connection_args, client_settings, load, non_negative
from minibus.errors import UserError, format_validation_error
from minibus.observe.topics import schema


def register(sub) -> None:
    p = sub.add_parser(
        "pub", help="publish a stimulus, feedback, sensor reading or any message", description=__doc__.splitlines()[0]
    )
    kinds = p.add_subparsers(dest="kind", metavar="KIND", required=True)

    st = kinds.add_parser("stimulus", help="a stimulus onset (--on) or offset (--off)")
    st.add_argument("name")
    onoff = st.add_mutually_exclusive_group(required=True)
    onoff.add_argument("--on", dest="present", action="store_true")
    onoff.add_argument("--off", dest="present", action="store_false")

    fb = kinds.add_parser("feedback", help="user feedback: caress (positive) or hit (negative)")
    fb.add_argument("gesture", choices=["caress", "hit"])
    fb.add_argument("intensity", type=float)
    fb.add_argument("--user", default=None)

    se = kinds.add_parser(
        "sensor",
        help="a raw sensor reading, as a hardware adapter would send it",
        description="DEVICE VALUE, by how the config's device kind is read: a level "
        "device (photosensor) LEVEL (0..1) | a tag reader (rfid) TAG|none | a "
        "presence device (camera) present|absent [--user ID] | a gesture device "
        "(touch) caress|hit INTENSITY [--user ID]",
    )
    se.add_argument("device", help="a sensor kind of the config (built in or under `devices:`)")
    se.add_argument("value", nargs="+")
    se.add_argument("--user", default=None)

    raw = kinds.add_parser(
        "raw",
        help="any message: SCHEMA KEY JSON (KEY relative to mini/<robot>/; SCHEMA "
        "a model of the robot's keys, a service's own included, e.g. Mood)",
    )
    raw.add_argument("schema")
    raw.add_argument("key")
    raw.add_argument("json")
    raw.add_argument("--unchecked", action="store_true", help="send the text as is, without validation")

    for q in (st, fb, se, raw):
        add_connection_args(q)
        q.add_argument("--repeat", type=int, default=1, help="publish this many times")
        q.add_argument("--interval", type=non_negative, default=0.1, help="seconds between repeats")
        q.set_defaults(func=run)


def _build(args, keys, vocab, sense: str | None = None, catalog=None) -> tuple[str, s.Message | str]:
    ctx = vocab.context()
    now = 0.0
    if args.kind == "stimulus":
        return keys.stimulus(args.name), s.Stimulus.model_validate(
            {"name": args.name, "present": args.present, "t": now}, context=ctx
        )
    if args.kind == "feedback":
        sign = 1.0 if args.gesture == "caress" else -1.0
        return keys.feedback(), s.Feedback.model_validate(
            {"gesture": args.gesture, "reward": sign * abs(args.intensity), "user_id": args.user, "source": "cli"},
            context=ctx,
        )
    if args.kind == "sensor":
        return keys.sensor(args.device), _sensor(args.device, args.value, args.user, sense)
    model = schema(args.schema, catalog)
    key = args.key if args.key.startswith("mini/") else f"{keys.prefix}/{args.key.lstrip('/')}"
    if args.unchecked:
        return key, args.json
    try:
        data = json.loads(args.json)
    except json.JSONDecodeError as exc:
        raise UserError(f"invalid JSON: {exc}") from None
    return key, model.model_validate(data, context=ctx)


def _sensor(device: str, value: list[str], user: str | None, sense: str | None) -> s.Message:
    def number(text: str) -> float:
        try:
            return float(text)
        except ValueError:
            raise UserError(f"{device}: {text!r} is not a number") from None

    if sense == "level":
        return s.LightReading(level=number(value[0]))
    if sense == "tag":
        return s.RfidReading(tag=None if value[0].lower() in ("none", "-") else value[0])
    if sense == "presence":
        if value[0] not in ("present", "absent"):
            raise UserError(f"{device}: say present or absent")
        return s.CameraReading(user_present=value[0] == "present", user_id=user)
    if len(value) < 2 or value[0] not in ("caress", "hit"):
        raise UserError(f"{device}: say caress|hit INTENSITY")
    return s.TouchReading(gesture=value[0], intensity=number(value[1]), user_id=user)


def run(args) -> int:
    config, raw, vocab = load(args)
    settings, robot = client_settings(args, config)
    from minibus.bus.keys import Keys
    from minibus.config.spec import spec_of

    sense = None
    if args.kind == "sensor":
        try:
            sense = spec_of(raw).registry.sensor(args.device).sense
        except KeyError as exc:
            raise UserError(exc.args[0]) from None
    if args.kind == "stimulus" and vocab.stimuli and args.name not in vocab.stimuli:
        raise UserError(f"unknown stimulus {args.name!r}; the config's: {', '.join(sorted(vocab.stimuli))}")
    catalog = None
    if args.kind == "raw":  # the robot's models, a service's own included
        from minibus.observe.catalog import catalog_of

        catalog = catalog_of(raw)
    try:
        key, msg = _build(args, Keys(robot), vocab, sense, catalog)
    except ValidationError as exc:
        raise UserError(f"invalid {args.kind}: {format_validation_error(exc, first=True)}") from None
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.repeat < 1:
        raise UserError("--repeat must be at least 1")
    session = open_session(settings, identity=OPERATOR)
    try:
        bus = Bus(session, robot, vocab)
        for i in range(args.repeat):
            if isinstance(msg, str):
                bus.publish_raw(key, msg)
            else:
                bus.publish(key, msg)
            if i + 1 < args.repeat:
                time.sleep(args.interval)
        time.sleep(0.1)  # let the session flush before it closes
    finally:
        session.close()
    shown = msg if isinstance(msg, str) else msg.model_dump_json()
    print(f"{key} {shown}")
    return 0
