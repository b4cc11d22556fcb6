"""``minibus experiment`` and ``minibus train``: outputs and user errors (exit 2, one line)."""

import json

import pytest

from minibus.cli.main import main

FAST = [
    "--set",
    "anticipation.rounds=3",
    "--set",
    "anticipation.shown_rounds=[1,3]",
    "--set",
    "timing.rounds=3",
    "--set",
    "users.rounds=3",
    "--set",
    "selection.rounds=5",
    "--set",
    "wellbeing.train_rounds=5",
    "--set",
    "wellbeing.steps=80",
    "--set",
    "wellbeing.seeds=1",
    "--set",
    "habituation.train_rounds=3",
    "--set",
    "adaptation.train_rounds=3",
    "--set",
    "adaptation.extinction_rounds=3",
    "--set",
    "adaptation.recovery_rounds=3",
]


def _code(out_dir, *names) -> int:
    """The exit status the metrics written call for: 1 when any experiment failed its pass
    conditions, else 0."""
    passes = [json.loads((out_dir / n / "metrics.json").read_text()).get("pass") for n in names]
    return 1 if False in passes else 0


ALL = ("anticipation", "timing", "users", "selection", "wellbeing", "habituation", "adaptation")


@pytest.mark.slow
def test_experiment_all_writes_figures_and_metrics(tmp_path, capsys):
    code = main(["experiment", "all", "--out", str(tmp_path), "--seed", "1", *FAST])
    assert code == _code(tmp_path, *ALL) == 1  # 3 rounds of training cannot pass
    out = capsys.readouterr().out
    for name in ("anticipation", "timing", "users", "selection", "wellbeing", "habituation", "adaptation"):
        assert (tmp_path / name / f"{name}.png").stat().st_size > 10_000
        m = json.loads((tmp_path / name / "metrics.json").read_text())
        assert m and name in out
    m = json.loads((tmp_path / "anticipation" / "metrics.json").read_text())
    assert set(m["rounds"]) == {"1", "3"}
    sel = json.loads((tmp_path / "selection" / "metrics.json").read_text())
    assert sel["total"] == 15
    assert len(json.loads((tmp_path / "wellbeing" / "metrics.json").read_text())["wellbeing"]) == 80


@pytest.mark.slow
def test_an_experiment_exits_1_when_its_pass_conditions_fail_and_0_when_they_hold(tmp_path, capsys):
    assert main(["experiment", "timing", "--out", str(tmp_path / "ok")]) == 0
    assert json.loads((tmp_path / "ok/timing/metrics.json").read_text())["pass"] is True
    capsys.readouterr()
    # drawn independently, the delays spread and the on-time control fails (docs/model.md §8)
    assert main(["experiment", "timing", "--out", str(tmp_path / "bad"), "--set", "timing.draw=independent"]) == 1
    out, err = capsys.readouterr()
    assert "pass: False" in out and "timing: the pass conditions do not hold" in err
    for name, extra in (
        ("users", ["users.rounds=5", "users.caress_min=0", "users.caress_max=0"]),  # no caress
        ("selection", ["selection.rounds=2"]),
        # its pass was a dict of conditions, which never read as False (review)
        (
            "wellbeing",
            ["wellbeing.train_rounds=5", "wellbeing.seeds=0", "wellbeing.steps=80", "wellbeing.paper_min=99"],
        ),
    ):
        sets = [a for x in extra for a in ("--set", x)]
        assert main(["experiment", name, "--out", str(tmp_path / name), *sets]) == 1, name
        assert json.loads((tmp_path / name / name / "metrics.json").read_text())["pass"] is False


def test_same_seed_same_file(tmp_path):
    for d in ("a", "b"):
        main(["experiment", "timing", "--out", str(tmp_path / d), "--seed", "5", "--set", "timing.rounds=10"])
    assert (tmp_path / "a/timing/metrics.json").read_bytes() == (tmp_path / "b/timing/metrics.json").read_bytes()


@pytest.mark.slow
def test_model_overrides_reach_the_experiment(tmp_path):
    args = [
        "experiment",
        "anticipation",
        "--out",
        str(tmp_path),
        "--set",
        "anticipation.rounds=1",
        "--set",
        "anticipation.shown_rounds=[1]",
    ]
    assert main(args) == 1  # one round of training: the pass conditions do not hold
    base = json.loads((tmp_path / "anticipation/metrics.json").read_text())
    assert main(args + ["--set", "dopamine.eta=1.0"]) == 1
    undiscounted = json.loads((tmp_path / "anticipation/metrics.json").read_text())
    assert undiscounted["rounds"]["1"]["reward_peak"] > base["rounds"]["1"]["reward_peak"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["experiment", "dance"], "unknown experiment 'dance'"),
        (["experiment", "timing", "--set", "timing.rounds"], "SECTION.KEY=VALUE"),
        (["experiment", "timing", "--set", "timing.round=3"], "--set 'timing.round=3': timing.round: unknown key"),
        (["experiment", "timing", "--set", "timing.rounds=many"], "timing.rounds"),
        (["experiment", "timing", "--set", "bus.mode=peer"], "unknown section 'bus'"),
        (["experiment", "timing", "--set", "dopamine.tau=-1"], "--set 'dopamine.tau=-1': dopamine.tau"),
        (["experiment", "timing", "--config", "/nonexistent.yaml"], "cannot read config"),
        (["experiment", "wellbeing", "--model", "/nonexistent.npz"], "does not exist"),
        (["experiment", "timing", "--model", "/nonexistent.npz"], "only used by"),
        (["train", "--rounds", "0", "--out", "/tmp/x.npz"], "--rounds"),
    ],
)
def test_user_errors_exit_2_with_one_line(args, message, capsys, tmp_path):
    if "--out" not in args and args[0] == "experiment":
        args = args + ["--out", str(tmp_path)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("minibus: error: ") and message in err
    assert err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.slow
def test_train_then_wellbeing_with_the_model(tmp_path, capsys):
    model = tmp_path / "mini.npz"
    assert main(["train", "--rounds", "200", "--out", str(model), "--seed", "2"]) == 0
    assert model.is_file() and "saved" in capsys.readouterr().out
    code = main(
        [
            "experiment",
            "wellbeing",
            "--model",
            str(model),
            "--out",
            str(tmp_path),
            "--set",
            "wellbeing.steps=100",
            "--set",
            "wellbeing.seeds=1",
        ]
    )
    assert code == _code(tmp_path, "wellbeing")
    m = json.loads((tmp_path / "wellbeing/metrics.json").read_text())
    assert len(m["wellbeing"]) == 100


def test_wellbeing_refuses_a_corrupt_or_foreign_model(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"garbage")
    assert main(["experiment", "wellbeing", "--model", str(bad), "--out", str(tmp_path)]) == 2
    assert "corrupt" in capsys.readouterr().err
    model = tmp_path / "m.npz"
    assert main(["train", "--rounds", "2", "--out", str(model)]) == 0
    capsys.readouterr()
    assert (
        main(
            [
                "experiment",
                "wellbeing",
                "--model",
                str(model),
                "--out",
                str(tmp_path),
                "--set",
                "processes.feeding.action=munch",
            ]
        )
        == 2
    )
    assert "made for actions" in capsys.readouterr().err


def test_progress_bar_draws_on_a_terminal_only():
    import io

    from minibus.observe.progress import Progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty, pipe = Tty(), io.StringIO()
    for stream in (tty, pipe):
        with Progress(10, label="train", stream=stream) as bar:
            for i in range(10):
                bar.update(i + 1)
    drawn = tty.getvalue()
    assert "train" in drawn and "10/10" in drawn
    assert "\n" in drawn[drawn.rindex("10/10") :]  # the finished bar stays on its own line
    assert pipe.getvalue() == ""
