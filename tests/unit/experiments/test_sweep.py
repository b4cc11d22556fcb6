"""``minibus sweep``: a grid of overrides and seeds on loky workers and on a Dask cluster,
its table, resuming, heatmaps, and user errors (exit 2, one line)."""

import csv
import io
import json
import math
import sys

import pytest

from minibus.cli.main import main
from minibus.experiments import runner
from minibus.experiments import sweep as sw
from minibus.testing import free_port

FAST = ["--set", "timing.rounds=3"]
GRID = ["--grid", "dopamine.alpha_v=0.01,0.1", "--grid", "dopamine.lambda=0.5"]


def children(psutil):
    """Child processes, but the resource trackers (one per interpreter, they end with it)."""
    return {p.pid for p in psutil.Process().children(recursive=True) if "resource_tracker" not in " ".join(p.cmdline())}


def read_rows(out):
    return [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]


def by_point(rows):
    return {(r["dopamine.alpha_v"], r["dopamine.lambda"], r["seed"]): r for r in rows}


def sweep_cli(out, *extra):
    return main(["sweep", "timing", *GRID, "--seeds", "1-2", *FAST, "--out", str(out), *extra])


@pytest.mark.slow
def test_local_grid_runs_every_point_and_seed_like_minibus_experiment(tmp_path, capsys):
    import psutil  # a dependency of distributed (dev extra)

    out = tmp_path / "sweep"
    before = children(psutil)
    assert sweep_cli(out, "--jobs", "2", "--pass", "late.dip<-0.01") == 0
    # the two loky workers are gone once the sweep returns
    assert children(psutil) <= before
    assert "4 runs" in capsys.readouterr().out
    rows = by_point(read_rows(out))
    assert set(rows) == {(a, 0.5, s) for a in (0.01, 0.1) for s in (1, 2)}
    assert len({r["run_id"] for r in rows.values()}) == 4
    # each row holds what `minibus experiment` writes for that point and seed
    for alpha, seed in ((0.01, 1), (0.1, 2)):
        exp = tmp_path / f"exp-{alpha}-{seed}"
        code = main(
            [
                "experiment",
                "timing",
                "--out",
                str(exp),
                "--seed",
                str(seed),
                *FAST,
                "--set",
                f"dopamine.alpha_v={alpha}",
                "--set",
                "dopamine.lambda=0.5",
            ]
        )
        metrics = json.loads((exp / "timing" / "metrics.json").read_text())
        assert code == (0 if metrics["pass"] else 1)
        row = rows[(alpha, 0.5, seed)]
        assert row["experiment"] == "timing"
        assert {k: row[k] for k in sw.flatten(metrics)} == sw.flatten(metrics)
    # the grid changes the runs: another learning rate, another reward peak
    assert rows[(0.01, 0.5, 1)]["early.burst"] != rows[(0.1, 0.5, 1)]["early.burst"]
    # the CSV is the same table, in plan order (first axis slowest, then seed)
    with open(out / "runs.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert [(float(r["dopamine.alpha_v"]), int(r["seed"])) for r in table] == [(0.01, 1), (0.01, 2), (0.1, 1), (0.1, 2)]
    assert list(table[0])[:5] == ["run_id", "experiment", "dopamine.alpha_v", "dopamine.lambda", "seed"]
    for r in table:
        assert float(r["late.dip"]) == rows[(float(r["dopamine.alpha_v"]), 0.5, int(r["seed"]))]["late.dip"]
    assert (out / "pass-late.dip_lt_-0.01.png").stat().st_size > 5_000


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_table(tmp_path, capsys):
    import distributed

    local, remote = tmp_path / "local", tmp_path / "dask"
    assert sweep_cli(local, "--jobs", "1") == 0
    with distributed.LocalCluster(
        processes=False,
        n_workers=1,
        threads_per_worker=2,
        host="127.0.0.1",
        protocol="tcp",
        dashboard_address=None,
        scheduler_port=0,
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        assert sweep_cli(remote, "--scheduler", address, "--scheduler-timeout", "10") == 0
        # the work went to the cluster
        prefixes = set(cluster.scheduler.task_prefixes)
    assert any("run_point" in p for p in prefixes)
    assert by_point(read_rows(remote)) == by_point(read_rows(local))
    assert "4 runs" in capsys.readouterr().out


@pytest.mark.slow
def test_resume_runs_nothing_new_then_only_what_is_missing(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert sweep_cli(out, "--jobs", "1") == 0
    first = (out / "runs.jsonl").read_text()
    capsys.readouterr()
    assert sweep_cli(out, "--jobs", "1") == 0
    assert "0 runs in" in capsys.readouterr().out
    assert (out / "runs.jsonl").read_text() == first
    # a sweep killed while writing: one run lost, the next line cut short
    lines = first.splitlines(keepends=True)
    (out / "runs.jsonl").write_text("".join(lines[:3]) + lines[3][:25])
    assert sweep_cli(out, "--jobs", "1") == 0
    text = capsys.readouterr().out
    assert "1 run in" in text and "3 of 4 already" in text
    again = read_rows(out)
    assert len(again) == 4 and by_point(again) == by_point([json.loads(x) for x in lines])
    # a wider grid runs only the new points
    assert (
        main(
            [
                "sweep",
                "timing",
                "--grid",
                "dopamine.alpha_v=0.01,0.1,0.3",
                "--grid",
                "dopamine.lambda=0.5",
                "--seeds",
                "1-2",
                *FAST,
                "--out",
                str(out),
                "--jobs",
                "1",
            ]
        )
        == 0
    )
    assert "2 runs" in capsys.readouterr().out
    assert len(read_rows(out)) == 6
    # another fixed --set is another configuration: rerun, not skipped
    assert (
        main(["sweep", "timing", *GRID, "--seeds", "1", "--set", "timing.rounds=2", "--out", str(out), "--jobs", "1"])
        == 0
    )
    assert "2 runs" in capsys.readouterr().out


def test_a_finished_sweep_runs_nothing_on_a_second_call(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["sweep", "timing", "--seeds", "3", *FAST, "--out", str(out), "--jobs", "1"]) == 0
    capsys.readouterr()
    assert main(["sweep", "timing", "--seeds", "3", *FAST, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "0 runs" in text and "1 of 1 already in the table" in text


def test_grid_keys_are_those_of_set():
    # `lambda` is the config's name (as for --set; `lambda_` and `lam` are refused below)
    runs = sw.plan("timing", sw.parse_grid(["dopamine.lambda=0.5,0.9"]), [1, 2])
    assert [r.setup.config.dopamine.lam for r in runs] == [0.5, 0.5, 0.9, 0.9]
    assert [r.seed for r in runs] == [1, 2, 1, 2]
    runs = sw.plan("timing", sw.parse_grid(["timing.rounds=2,4", "processes.feeding.rate=-0.7"]), [0])
    assert [r.setup.params["timing"].rounds for r in runs] == [2, 4]
    assert all(r.setup.config.processes[1].rate == -0.7 for r in runs)


def test_every_registered_experiment_can_be_planned():
    for name in runner.NAMES:
        runs = sw.plan(name, sw.parse_grid(["dopamine.tau=10,20"]), [1])
        assert len(runs) == 2 and runs[0].run_id != runs[1].run_id


def test_parse_grid_and_seeds():
    (axis,) = sw.parse_grid(["anticipation.shown_rounds=[1,3],[2, 4]"])
    assert axis.values == ([1, 3], [2, 4])
    (axis,) = sw.parse_grid(["dopamine.trace_end=horizon,reward"])
    assert axis.values == ("horizon", "reward")
    assert sw.parse_seeds("1-3,7,2") == [1, 2, 3, 7]
    assert sw.parse_seeds("0") == [0]


def test_flatten_names_every_leaf():
    m = {"a": {"b": 1, "c": [True, {"d": 2.5}]}, "e": [], "f": "x"}
    assert sw.flatten(m) == {"a.b": 1, "a.c.0": True, "a.c.1.d": 2.5, "e": [], "f": "x"}


def test_pass_fractions_count_per_cell_and_pool_other_axes():
    axes = sw.parse_grid(["s.x=1,2", "s.y=a,b", "s.z=0,1"])
    rows = []
    # cell (x=1, y=a): 3 of 4 pass; (x=2, y=b): 0 of 2 (one run lacks the metric)
    for z, ok in ((0, True), (0, True), (1, True), (1, False)):
        rows.append({"s.x": 1, "s.y": "a", "s.z": z, "ok": ok, "v": 1.0 if ok else 0.0})
    rows += [
        {"s.x": 2, "s.y": "b", "s.z": 0, "ok": False, "v": 0.0},
        {"s.x": 2, "s.y": "b", "s.z": 1, "ok": False, "v": 0.0},
        {"s.x": 2, "s.y": "b"},
    ]
    xs, ys, frac, count = sw.pass_fractions(rows, axes, sw.Condition("ok"))
    assert xs == [1, 2] and ys == ["a", "b"]
    assert frac[0, 0] == 0.75 and count[0, 0] == 4
    assert frac[1, 1] == 0.0 and count[1, 1] == 2
    assert math.isnan(frac[0, 1]) and count[0, 1] == 0
    _, _, frac2, _ = sw.pass_fractions(rows, axes, sw.parse_condition("v>=0.5"))
    assert frac2[0, 0] == 0.75
    _, _, frac3, _ = sw.pass_fractions(rows, axes, sw.parse_condition("ok==false"))
    assert frac3[0, 0] == 0.25 and frac3[1, 1] == 1.0
    assert sw.default_conditions(rows, ["s.x", "s.y", "s.z"]) == [sw.Condition("ok")]


def test_boolean_metrics_are_the_default_pass_conditions(tmp_path, capsys):
    out = tmp_path / "users"
    assert (
        main(
            [
                "sweep",
                "users",
                "--grid",
                "dopamine.alpha_v=0.03,0.3",
                "--seeds",
                "1",
                "--set",
                "users.rounds=2",
                "--out",
                str(out),
                "--jobs",
                "1",
            ]
        )
        == 0
    )
    assert "5 heatmaps" in capsys.readouterr().out  # engages twice, the two conditions, and pass
    assert (out / "pass-pass.png").is_file() and (out / "pass-conditions.friendly_played.png").is_file()
    assert (out / "pass-friendly.engages.png").is_file()
    assert (out / "pass-unfriendly.engages.png").is_file()


@pytest.mark.parametrize(
    "args, message",
    [
        (["dance"], "unknown experiment 'dance'"),
        (["timing", "--grid", "dopamine.alpha=0.01,0.1"], "dopamine.alpha: unknown key"),
        (["timing", "--grid", "dopamine.lambda_=0.5"], "dopamine.lambda_: unknown key"),
        (["timing", "--grid", "dopamine.lam=0.5"], "dopamine.lam: unknown key"),
        (["timing", "--grid", "dopamine.alpha_v=0.01,lots"], "--grid dopamine.alpha_v=lots"),
        (["timing", "--grid", "dopamine.tau=-1"], "dopamine.tau"),
        (["timing", "--grid", "dopamine.micro_t=20,700"], "horizon must be at least micro_t"),
        (["timing", "--grid", "dopamine.tau=1,1.0"], "same configuration"),
        (["timing", "--grid", "dopamine.tau"], "expected SECTION.KEY=V1,V2"),
        (["timing", "--grid", "dopamine.tau=1,,2"], "an empty value"),
        (["timing", "--grid", "bus.mode=peer"], "unknown section 'bus'"),
        (["timing", "--seeds", "20-1"], "bad --seeds '20-1'"),
        (["timing", "--seeds", "one"], "bad --seeds 'one'"),
        (["timing", "--seeds", "-2"], "bad --seeds '-2'"),
        (["timing", "--jobs", "0"], "bad --jobs '0'"),
        (["timing", "--jobs", "2", "--scheduler", "tcp://127.0.0.1:1"], "--jobs is for local"),
        (["timing", "--scheduler", "nowhere"], "bad --scheduler 'nowhere'"),
        (["timing", "--pass", "correct"], "bad --pass 'correct'"),
        (["timing", "--pass", "late.burst>=high"], "needs a number"),
        (["timing", "--set", "timing.rounds=2", "--pass", "nope>=1", "--jobs", "1"], "no metric 'nope'"),
        (["timing", "--set", "timing.rounds=2", "--grid", "timing.rounds=2,3"], "both a --set and a --grid key"),
        (
            ["timing", "--set", "timing.process=flying", "--grid", "timing.rounds=1,2", "--jobs", "1"],
            "seed 7: unknown process 'flying'",
        ),
    ],
)
def test_user_errors_exit_2_with_one_line(args, message, capsys, tmp_path):
    assert main(["sweep", *args, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("minibus: error: ") and message in err, err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_unreachable_scheduler_is_one_line(capsys, tmp_path):
    address = f"tcp://127.0.0.1:{free_port()}"
    assert (
        main(
            [
                "sweep",
                "timing",
                "--seeds",
                "1",
                *FAST,
                "--out",
                str(tmp_path),
                "--scheduler",
                address,
                "--scheduler-timeout",
                "1",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert err.startswith(f"minibus: error: cannot reach the Dask scheduler at {address}")
    assert err.count("\n") == 1
    assert not (tmp_path / "runs.jsonl").read_text()


def test_a_second_sweep_into_the_same_table_is_refused(tmp_path):
    with sw.Table(tmp_path):
        with pytest.raises(sw.UserError, match="another sweep is writing"):
            with sw.Table(tmp_path):
                pass


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_on_a_terminal(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "stderr", _Tty())
    rep = sw.sweep(
        "timing",
        sw.parse_grid(["dopamine.tau=10,20"]),
        [1, 2],
        tmp_path,
        overrides=["timing.rounds=2"],
        jobs=1,
        heatmaps=False,
    )
    assert rep.ran == 4
    drawn = sys.stderr.getvalue()
    assert "sweep" in drawn and "4/4" in drawn


def test_an_interrupted_sweep_keeps_its_finished_runs(tmp_path, monkeypatch):
    real, calls = sw.run_point, []

    def interrupted(*args):
        calls.append(args)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(sw, "run_point", interrupted)
    axes = sw.parse_grid(["dopamine.tau=10,20"])
    with pytest.raises(KeyboardInterrupt):
        sw.sweep("timing", axes, [1, 2], tmp_path, overrides=["timing.rounds=2"], jobs=1)
    assert len(read_rows(tmp_path)) == 2
    with open(tmp_path / "runs.csv", newline="") as f:
        assert [(r["dopamine.tau"], r["seed"]) for r in csv.DictReader(f)] == [("10", "1"), ("10", "2")]
    monkeypatch.setattr(sw, "run_point", real)
    rep = sw.sweep("timing", axes, [1, 2], tmp_path, overrides=["timing.rounds=2"], jobs=1)
    assert (rep.ran, rep.skipped) == (2, 2)
