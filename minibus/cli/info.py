"""``minibus info FILE``: what a recording holds: duration, steps, topics, schemas, rates."""

from __future__ import annotations

import json

from minibus.record.recording import open_recording, summarize


def register(sub) -> None:
    p = sub.add_parser(
        "info",
        help="what a recording holds: duration, steps, messages per topic, rates",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("--json", action="store_true", help="one JSON object instead of a table")
    p.add_argument(
        "--recover",
        action="store_true",
        help="read the complete chunks of a file that was not closed (its recorder was killed)",
    )
    p.set_defaults(func=run)


def _size(n: int) -> str:
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n / 2**10:.1f} KiB" if n >= 2**10 else f"{n} B"


def run(args) -> int:
    rec = open_recording(args.file, recover=args.recover)
    s = summarize(rec)
    if args.json:
        print(json.dumps(s))
        return 0
    steps = f"{s['steps']} (steps {s['first_step']}-{s['last_step']})" if s["steps"] else "0"
    lines = [
        f"file:       {s['file']}" + ("" if s["complete"] else "  (incomplete: read its complete chunks)"),
        f"robot:      {s['robot_id']}  mode {s['mode']}  seed {s['seed'] if s['seed'] is not None else '-'}",
        f"duration:   {s['duration']:.3f} s",
        f"steps:      {steps}",
        f"messages:   {s['messages']} on {len(s['topics'])} topics",
        f"config:     sha256 {s['config_sha256'][:16] or '-'}",
        "model:      " + (f"sha256 {s['model_sha256'][:16]}" if s["model_sha256"] else "none (a fresh engine)"),
        f"attached:   {', '.join(s['attachments']) or '-'}",
        "",
    ]
    rows = [("topic", "schema", "count", "rate/s", "size")]
    prefix = f"mini/{s['robot_id']}/"
    rows += [
        (t["key"].removeprefix(prefix), t["schema"] or "-", str(t["count"]), f"{t['rate_hz']:.1f}", _size(t["bytes"]))
        for t in s["topics"]
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    for r in rows:
        lines.append("  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))))
    print("\n".join(lines))
    return 0
