"""``minibus up``: start the services of a robot config under the supervisor."""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from pydantic import ValidationError

from minibus.bus import BusSettings
from minibus.cli.common import load, port_arg, positive, seed_arg
from minibus.config.runtime import default_config_path
from minibus.errors import UserError, format_validation_error
from minibus.log import configure
from minibus.observe.metrics import MetricsServer
from minibus.observe.summary import SummaryCollector, plot
from minibus.run import loop as event_loop
from minibus.run.endpoints import RunFile, free_endpoint
from minibus.run.security import check as check_security
from minibus.run.statedir import StateLock
from minibus.run.supervisor import Supervisor


def register(sub) -> None:
    p = sub.add_parser(
        "up",
        help="start the robot's services (Ctrl-C stops them all)",
        description="Start every service of the config as a supervised child process, "
        "with the embedded Zenoh router and the clock in this process.",
    )
    p.add_argument("--config", default=None, help="robot config (default: config/robot.yaml)")
    p.add_argument("--sim", action="store_true", help="lock-stepped simulation: run --steps steps as fast as possible")
    p.add_argument(
        "--steps", type=int, default=None, help="number of steps (required with --sim; in real time: stop after them)"
    )
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of every service's random generator (default 0)")
    p.add_argument(
        "--tick",
        type=positive,
        default=None,
        metavar="S",
        help="wall seconds per tick in real time (default: the config's clock.dt)",
    )
    p.add_argument("--model", default=None, help="trained model (.npz) for the dopamine engine to start from")
    p.add_argument(
        "--state",
        default=None,
        metavar="DIR",
        help="where the dopamine engine checkpoints what it learns (default: state/<robot> in "
        "real time; a temporary directory, removed at the end, with --sim)",
    )
    p.add_argument("--summary-json", default=None, metavar="PATH", help="write the run's summary here")
    p.add_argument("--plot", default=None, metavar="PNG", help="draw well-being, deficits and actions here")
    p.add_argument(
        "--record",
        default=None,
        metavar="OUT.mcap",
        help="record the run's bus into an MCAP file (see `minibus record`; replay it with "
        "`minibus replay OUT.mcap --verify`)",
    )
    p.add_argument(
        "--endpoint",
        default=None,
        help="embedded router endpoint (default: the config's bus.endpoint; with --sim a free "
        "port on 127.0.0.1, shown in the first line and found by the tools given this --config)",
    )
    p.add_argument(
        "--connect",
        default=None,
        metavar="ENDPOINT",
        help="join an existing Zenoh router (zenohd) as clients instead of embedding one, "
        "e.g. tcp/192.168.1.10:7447 for a robot that spans machines",
    )
    p.add_argument(
        "--degraded",
        action="store_true",
        help="start even when a device fails the checks of `minibus doctor` (its service then fails alone)",
    )
    p.add_argument(
        "--only",
        default=None,
        metavar="GROUPS",
        help="run only these groups (comma-separated; `clock` is the clock): a part of a robot "
        "split across machines, joined through a router (--connect)",
    )
    p.add_argument(
        "--except",
        dest="except_",
        default=None,
        metavar="GROUPS",
        help="run every group but these (comma-separated; `clock` is the clock)",
    )
    p.add_argument(
        "--security",
        default=None,
        metavar="DIR",
        help="authenticated services: the mutual TLS identities and access control of "
        "`minibus security init DIR` (default: the config's bus.security); tcp/ endpoints become tls/",
    )
    p.add_argument(
        "--in-process",
        action="store_true",
        help="run every service in this process, on one Zenoh session (fast simulation)",
    )
    p.add_argument(
        "--robots",
        type=int,
        default=None,
        metavar="N",
        help="run N robots (ids <robot_id>-1 ... -N, each its own keys, seed and state) in "
        "this process; implies --in-process",
    )
    p.add_argument(
        "--metrics",
        type=port_arg,
        default=None,
        metavar="PORT",
        help="serve Prometheus metrics on http://127.0.0.1:PORT/metrics (config: metrics: {enabled, host, port})",
    )
    p.add_argument(
        "--log-level",
        default=None,
        choices=["debug", "info", "warning", "error"],
        help="default: info; warning with --sim",
    )
    p.set_defaults(func=run)


def stimulus_actions(raw: dict) -> dict[str, str]:
    from minibus.config.spec import spec_of
    from minibus.run.inprocess import stimulus_actions as of

    return of(spec_of(raw))


def deficit_actions(raw: dict) -> dict[str, str]:
    """deficit -> action of the robot spec's processes (the figure's legend)."""
    from minibus.config.spec import spec_of

    model = spec_of(raw).model
    return dict(zip(model.deficit_names, model.action_names)) if model is not None else {}


LIVE_WINDOW = 3600  # steps of per-step history kept by an open-ended real-time run (an hour at 1 s)


def _check(args) -> None:
    if args.sim and not args.steps:
        raise UserError("--sim needs --steps N")
    if args.steps is not None and args.steps < 1:
        raise UserError("--steps must be at least 1")
    if args.robots is not None and args.robots < 1:
        raise UserError("--robots must be at least 1")
    if args.model is not None and not Path(args.model).is_file():
        raise UserError(f"model file {args.model} does not exist (train one with `minibus train --out PATH`)")
    if args.record is not None:
        from minibus.cli.record import check_out

        check_out(args.record, "--record")
    for option, path in (("--summary-json", args.summary_json), ("--plot", args.plot)):
        if path is not None:
            _writable_dir(Path(path).resolve().parent, option)


def _writable_dir(path: Path, option: str) -> None:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{option}: cannot create {path}: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK):
        raise UserError(f"{option}: {path} is not writable")


def _state_dir(args, robot_id: str) -> tuple[Path, bool]:
    """Where the dopamine engine checkpoints, and whether it is a temporary directory."""
    if args.state is None and args.sim:
        return Path(tempfile.mkdtemp(prefix="minibus-state-")), True
    state = Path(args.state or Path("state") / robot_id).resolve()
    _writable_dir(state, "--state")
    checkpoint = state / "dopamine.npz"
    if args.model is not None and checkpoint.exists():
        raise UserError(
            f"{checkpoint} holds what the robot has learned since its model: to start from "
            f"{args.model} instead, move that file away or pass --state with another directory"
        )
    return state, False


def _part(args, config) -> tuple[set[str] | None, bool]:
    """The groups this supervisor runs (``None``: all) and whether it runs the clock."""
    if args.only is None and args.except_ is None:
        return None, True
    if args.only is not None and args.except_ is not None:
        raise UserError("--only and --except exclude each other: say which groups run here one way")
    known = {s.group or s.name for s in config.services if s.enabled} | {"clock"}
    option, text = ("--only", args.only) if args.only is not None else ("--except", args.except_)
    named = {g.strip() for g in text.split(",") if g.strip()}
    unknown = sorted(named - known)
    if unknown or not named:
        raise UserError(
            f"{option} {text!r}: unknown group {', '.join(unknown) or '(none)'}; groups: {', '.join(sorted(known))}"
        )
    chosen = named if args.only is not None else known - named
    if not chosen:
        raise UserError(f"{option} {text!r} leaves nothing to run here")
    return chosen - {"clock"}, "clock" in chosen


def _start_model(args, raw: dict, state: Path) -> Path | None:
    """The file the dopamine engine will start from: its checkpoint, else --model, else
    the dopamine service's ``model`` param (see services.dopamine.service)."""
    checkpoint = state / "dopamine.npz"
    if checkpoint.exists():
        return checkpoint
    if args.model:
        return Path(args.model).resolve()
    from minibus.config.paths import resolve
    from minibus.config.spec import spec_of

    for spec in spec_of(raw).runtime.services:
        if spec.enabled and spec.cls.startswith("services.dopamine:") and spec.params.get("model"):
            return resolve(spec.params["model"])
    return None


def print_summary(summary: dict, elapsed: float | None = None, out=sys.stderr) -> None:
    steps = summary["steps"]
    mean_key = f"mean_wellbeing_60_{steps}"
    mean = summary.get(mean_key)

    def fmt(x):
        return "-" if x is None else f"{x:.1f}"

    took = f" in {elapsed:.2f} s" if elapsed is not None else ""
    if not summary["steps_recorded"]:  # nothing to summarise: say why instead of "0 steps, -"
        print(
            f"minibus: {summary['steps']} steps{took}; no well-being recorded (no homeostasis state was "
            "published: does the config run the homeostasis service?)",
            file=out,
            flush=True,
        )
        return
    heard = summary.get("steps_heard", summary["steps_recorded"])  # fewer: some states never reached the summary
    counted = f"{steps} step{'s' if steps != 1 else ''}{took}" + (f" ({heard} of them heard)" if heard < steps else "")
    lines = [
        f"minibus: {counted}; well-being initial {fmt(summary['initial_wellbeing'])}, "
        f"mean {fmt(summary['mean_wellbeing'])}" + (f", mean over steps 60-{steps} {fmt(mean)}" if mean else ""),
        "  final deficits: " + ", ".join(f"{k} {v:.1f}" for k, v in summary["final_deficits"].items()),
        "  actions started: " + (", ".join(f"{k} {v}" for k, v in summary["actions"].items()) or "none"),
        "  stimuli seen: " + (", ".join(f"{k} {v}" for k, v in summary["stimuli"].items()) or "none"),
    ]
    print("\n".join(lines), file=out, flush=True)


def run(args) -> int:
    args.config = Path(args.config) if args.config else None
    connect, args.connect, args.robot = args.connect, None, None
    config, raw, vocabulary = load(args)
    _check(args)
    if args.model is not None:  # a corrupt model, or one made for other processes: one line, before any start
        from minibus.config.spec import spec_of
        from minibus.model.persistence import load as load_model

        if (model_config := spec_of(raw).model) is not None:
            load_model(args.model, model_config)
    if args.endpoint:
        config.bus.endpoint = args.endpoint
    if connect:
        config.bus = config.bus.model_copy(update={"mode": "client", "connect": [connect]})
    if args.security:
        config.bus.security = args.security
    if connect or args.endpoint or args.security:
        try:
            config.bus = BusSettings.model_validate(config.bus.model_dump())
        except ValidationError as exc:
            raise UserError(f"--connect/--endpoint/--security: {format_validation_error(exc, first=True)}") from None
    if config.bus.security:
        check_security(config.bus.security, raw, config)
    # a simulation needs no fixed port: one the OS picks, unless --endpoint names one (minibus.run.endpoints)
    free = args.sim and not args.endpoint and not connect and config.bus.mode == "embedded" and not config.bus.connect
    if free:
        config.bus.endpoint = free_endpoint(config.bus.endpoint)
    hint = f"; tools: --connect {config.bus.endpoint}" if free else ""
    configure(args.log_level or ("warning" if args.sim else None))
    if not config.services:
        raise UserError("the config lists no services")
    if args.in_process or args.robots is not None:
        if args.only or args.except_:
            raise UserError("--in-process runs the whole robot in this process: it does not take --only/--except")
        if config.bus.security:
            raise UserError(
                "--in-process runs every service on one session, with no link between them "
                "to authenticate: run the secured robot without --in-process"
            )
        if args.record:
            raise UserError(
                "--record starts its recorder before the supervisor's clock; with --in-process, "
                "run `minibus record OUT.mcap` beside the robot instead"
            )
    groups, run_clock = _part(args, config)
    from minibus.cli.doctor import failing

    # every device the config names opens, or no start (minibus doctor); with --degraded the
    # robot starts anyway and each service whose device failed runs on without it
    if bad := failing(config, groups):
        if not args.degraded:
            raise UserError(
                "a device failed its check: "
                + "; ".join(c.line(0) for c in bad)
                + " (`minibus doctor` checks them all; `--degraded` starts without it)"
            )
        print(
            f"minibus up: --degraded: starting without {', '.join(c.service for c in bad)}: "
            + "; ".join(c.line(0) for c in bad),
            file=sys.stderr,
        )
    if args.sim and not run_clock:
        raise UserError(
            "--sim needs the clock in this part (a part without it runs in real time, stepped by the clock of another)"
        )
    state, temp_state = _state_dir(args, config.robot_id)
    lock = StateLock(state).acquire(f"robot {config.robot_id!r} on {config.bus.endpoint}")
    runfile = (
        RunFile(args.config or default_config_path()).write(config.bus.endpoint, config.robot_id)
        if config.bus.mode == "embedded"
        else None
    )  # `minibus echo --config` of this file finds the robot
    run_options = {
        "state_dir": str(state.resolve()),
        "temporary_state": temp_state,
        "model": str(Path(args.model).resolve()) if args.model else None,
        "degraded": bool(args.degraded),
    }
    if args.in_process or args.robots is not None:
        try:
            return _run_in_process(args, config, raw, vocabulary, run_options, hint)
        finally:
            if runfile is not None:
                runfile.remove()
            lock.release()
            if temp_state:
                shutil.rmtree(state, ignore_errors=True)
    collector: SummaryCollector | None = None
    metrics_settings = config.metrics
    if args.metrics is not None:
        metrics_settings = metrics_settings.model_copy(update={"enabled": True, "port": args.metrics})
    metrics: MetricsServer | None = None

    async def started(sup: Supervisor) -> None:
        nonlocal collector
        collector = SummaryCollector(sup.bus, stimulus_actions(raw), window=args.steps or LIVE_WINDOW)
        collector.start()
        mode = f"simulation, {args.steps} steps, seed {args.seed}" if args.sim else "real time, Ctrl-C to stop"
        where = (
            f"the embedded router on {config.bus.endpoint}"
            if config.bus.mode == "embedded"
            else f"{config.bus.mode} of {', '.join(config.bus.connect_endpoints() or config.bus.listen)}"
        )
        part = (
            ""
            if groups is None
            else f" (part: {', '.join(sorted(groups)) or 'none'}{'' if run_clock else '; the clock runs elsewhere'})"
        )
        print(
            f"minibus: robot {config.robot_id!r} up with {len(sup.children)} processes{part}, {where} ({mode}{hint})",
            file=sys.stderr,
            flush=True,
        )
        if metrics is not None:
            metrics.attach(sup.bus)
            sup.clock.on_phase = metrics.observe_phase
            print(f"minibus: Prometheus metrics on {metrics.url}", file=sys.stderr, flush=True)

    async def finished(sup: Supervisor) -> None:
        steps = sup.clock.step if sup.clock else 0
        if steps == 0 or collector is None:
            return
        await collector.wait_for_step(steps - 1)
        summary = collector.summary(steps, args.seed)
        print_summary(summary, sup.clock.elapsed if sup.clock else None)
        try:
            if args.summary_json:
                Path(args.summary_json).write_text(json.dumps(summary, indent=1) + "\n")
                print(f"minibus: summary written to {args.summary_json}", file=sys.stderr)
            if args.plot:
                plot(summary, args.plot, deficit_actions(raw))
                print(f"minibus: figure written to {args.plot}", file=sys.stderr)
        except OSError as exc:
            sup.error = f"cannot write the run's summary: {exc}"
            sup.exit_code = 1

    recording = None
    if args.record is not None:
        from minibus.record.recorder import RecorderProcess

        recording = RecorderProcess(
            args.record,
            config,
            raw,
            sim=args.sim,
            steps=args.steps,
            seed=args.seed,
            model=_start_model(args, raw, state),
        )

    from minibus.config.spec import spec_of

    sup = Supervisor(
        spec_of(raw).with_runtime(config),
        sim=args.sim,
        steps=args.steps,
        period=args.tick,
        log_level=args.log_level or ("warning" if args.sim else None),
        seed=args.seed,
        run=run_options,
        on_started=started,
        on_finished=finished,
        groups=groups,
        clock=run_clock,
        before_clock=recording.start if recording else None,
    )
    try:
        if metrics_settings.enabled:
            metrics = MetricsServer(metrics_settings)
        code = event_loop.run(sup.run())
    finally:
        if runfile is not None:
            runfile.remove()
        lock.release()
        if recording is not None:
            recording.stop()
        if metrics is not None:
            metrics.close()
        if temp_state:
            shutil.rmtree(state, ignore_errors=True)
    if sup.error:
        print(f"minibus: error: {sup.error}", file=sys.stderr)
    elif code == 0 and not temp_state and (state / "dopamine.npz").exists():
        print(f"minibus: what the robot learned is in {state / 'dopamine.npz'}", file=sys.stderr)
    return code


def _run_in_process(args, config, raw, vocabulary, run_options, hint: str = "") -> int:
    """``--in-process`` / ``--robots N``: every service in this process (minibus.run.inprocess)."""
    from minibus.run.inprocess import InProcess

    def started(run: InProcess) -> None:
        n = len(run.robots)
        mode = f"simulation, {args.steps} steps, seed {args.seed}" if args.sim else "real time, Ctrl-C to stop"
        where = (
            f"the embedded router on {config.bus.endpoint}"
            if config.bus.mode == "embedded"
            else f"{config.bus.mode} of {', '.join(config.bus.connect_endpoints() or config.bus.listen)}"
        )
        who = (
            f"robot {config.robot_id!r}"
            if n == 1
            else f"{n} robots ({run.robots[0].robot_id} ... {run.robots[-1].robot_id})"
        )
        print(f"minibus: {who} up in one process, {where} ({mode}{hint})", file=sys.stderr, flush=True)

    from minibus.config.spec import spec_of

    run = InProcess(
        spec_of(raw).with_runtime(config),
        sim=args.sim,
        steps=args.steps,
        period=args.tick,
        seed=args.seed,
        robots=args.robots or 1,
        run=run_options,
        summary_window=args.steps or LIVE_WINDOW,
        on_started=started,
    )
    code = event_loop.run(run.run())
    if run.error:
        print(f"minibus: error: {run.error}", file=sys.stderr)
        return code
    summaries = run.summaries()
    if not summaries:
        return code
    if len(run.robots) == 1:
        summary = next(iter(summaries.values()))
        print_summary(summary, run.elapsed)
    else:
        steps = sum(s["steps_recorded"] for s in summaries.values())
        means = [s["mean_wellbeing"] for s in summaries.values() if s["mean_wellbeing"] is not None]
        took = f" in {run.elapsed:.2f} s" if run.elapsed is not None else ""
        steady = ""
        if run.steady is not None and run.steady[0] > 0:
            steady = f" ({1e6 * run.steady[1] / run.steady[0]:.0f} us a robot-step after step {run.warm_step})"
        print(
            f"minibus: {len(summaries)} robots, {steps} robot-steps{took}{steady}; mean well-being "
            f"{min(means):.1f} to {max(means):.1f}",
            file=sys.stderr,
            flush=True,
        )
        summary = {"robots": summaries}
    try:
        if args.summary_json:
            Path(args.summary_json).write_text(json.dumps(summary, indent=1) + "\n")
            print(f"minibus: summary written to {args.summary_json}", file=sys.stderr)
        if args.plot and len(run.robots) == 1:
            plot(summary, args.plot, deficit_actions(raw))
            print(f"minibus: figure written to {args.plot}", file=sys.stderr)
        elif args.plot:
            print("minibus: --plot draws one robot's run: no figure for a fleet", file=sys.stderr)
    except OSError as exc:
        print(f"minibus: error: cannot write the run's summary: {exc}", file=sys.stderr)
        return 1
    return code
