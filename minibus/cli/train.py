"""``minibus train``: offline training with the selection protocol into a ``.npz`` model.

The protocol is the selection experiment's (``selection`` section of
config/experiments.yaml) with ``--rounds`` rounds; the model is saved atomically
(:mod:`minibus.model.persistence`) and can be given to ``minibus experiment wellbeing
--model`` or to the runtime's dopamine service.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from minibus.cli.common import seed_arg
from minibus.errors import UserError
from minibus.experiments import selection
from minibus.experiments.runner import load_setup
from minibus.model import persistence
from minibus.model.dopamine import DopamineEngine
from minibus.observe.progress import Progress


def register(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train the dopamine model offline and save it (.npz)",
        description="Train with the selection protocol (paper §4.5) and save the model.",
    )
    p.add_argument("--rounds", type=int, default=None, metavar="N", help="training rounds (default: selection.rounds)")
    p.add_argument("--out", required=True, metavar="PATH", help="model file to write (.npz)")
    p.add_argument("--seed", type=seed_arg, default=None, metavar="N")
    p.add_argument("--config", default=None, metavar="PATH")
    p.add_argument("--experiments-config", default=None, metavar="PATH")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", dest="overrides")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from minibus.config.spec import check_robot_file

    check_robot_file(args.config)  # the whole robot, cross-references included
    setup = load_setup(args.config, args.experiments_config, args.overrides)
    params = setup.params["selection"]
    rounds = params.rounds if args.rounds is None else args.rounds
    if rounds < 1:
        raise UserError("--rounds must be at least 1")
    seed = setup.seed if args.seed is None else args.seed
    engine = DopamineEngine(setup.config)
    t0 = time.perf_counter()
    with Progress(rounds, label="train") as bar:
        selection.train(engine, params, np.random.default_rng(seed), rounds=rounds, progress=bar)
    elapsed = time.perf_counter() - t0
    metrics, _ = selection.evaluate(engine, params)
    persistence.save(args.out, engine)
    print(
        f"trained {rounds} rounds in {elapsed:.2f} s; "
        f"{metrics['correct']}/{metrics['total']} situations correct; saved {args.out}"
    )
    return 0
