"""The run summary: what it counts, the onset dopamine, and the bounded window of a live run."""

from minibus.bus.schemas import ActionCommand, Decision, Dopamine, Feedback, HomeostasisState, Stimulus
from minibus.observe.summary import SummaryCollector, plot


def feed(c: SummaryCollector, steps: int) -> None:
    for step in range(steps):
        c._dopamine(Dopamine(action="eat", step=step, t=step, dopamine=float(step), expected_reward=0.0))
        c._decision(Decision(step=step, t=step, action="eat" if step % 2 else None))
        c._decision(Decision(step=step, t=step, action="eat", preview=True))  # previews do not count
        if step % 4 == 0:
            c._stimulus(Stimulus(name="broccoli", present=True, step=step, source="perception"))
            c._stimulus(Stimulus(name="broccoli", present=True, step=step, source="cli"))  # injected: not an onset
            c._command(ActionCommand(action="eat", command="start", step=step))
        c._feedback(Feedback(gesture="hit", reward=-1.0, step=step))
        c._state(
            HomeostasisState(step=step, t=step, deficits={"hunger": float(50 - step % 50)}, wellbeing=float(step % 100))
        )


def test_summary_counts_steps_onsets_and_decisions(tmp_path):
    c = SummaryCollector(bus=None, stimulus_actions={"broccoli": "eat"}, onset_window=3)
    feed(c, 100)
    s = c.summary(100, seed=4)
    assert s["steps_recorded"] == 100 and s["first_step"] == 0 and s["seed"] == 4
    assert s["mean_wellbeing_60_100"] == sum(range(60, 100)) / 40  # wellbeing = step here
    assert s["decisions"] == {"eat": 50, "idle": 50}
    assert s["stimuli"] == {"broccoli": 25} and s["actions"] == {"eat": 25}
    assert s["onsets"][1] == {"step": 4, "stimulus": "broccoli", "action": "eat", "dopamine": 6.0}
    assert s["feedback"] == {"count": 100, "total": -100.0}
    assert s["deficits"]["hunger"][:2] == [50.0, 49.0] and s["running"][:2] == ["idle", "eat"]
    plot(s, tmp_path / "run.png", {"hunger": "eat"})
    assert (tmp_path / "run.png").read_bytes()[:4] == b"\x89PNG"


def test_a_live_run_keeps_a_bounded_window():
    c = SummaryCollector(bus=None, stimulus_actions={"broccoli": "eat"}, onset_window=3, window=10)
    feed(c, 1000)
    s = c.summary(1000, seed=0)
    assert s["steps_recorded"] == 10 and s["first_step"] == 990 and len(s["wellbeing"]) == 10
    assert len(c.dopamine) <= 13 and len(c.onsets) <= 3 and len(c.starts) <= 3
    assert s["actions"] == {"eat": 250}  # totals still count the whole run
    assert s["feedback"]["count"] == 1000


def test_a_window_keeps_the_run_figures_of_the_whole_run():
    """With a window of 100 over 300 steps the summary said initial well-being 66.7 (the
    window's first, true 0) and mean 93.2 (the window's, true 59.4)."""
    c = SummaryCollector(bus=None, window=100)
    every = SummaryCollector(bus=None)
    for step in range(300):
        for col in (c, every):
            col._state(HomeostasisState(step=step, t=step, deficits={"hunger": 1.0}, wellbeing=step / 3))
    c._state(HomeostasisState(step=299, t=299, deficits={"hunger": 1.0}, wellbeing=299 / 3))  # re-sent: once
    s, whole = c.summary(300, seed=0), every.summary(300, seed=0)
    assert s["steps_recorded"] == 100 and s["first_step"] == 200
    assert s["initial_wellbeing"] == whole["initial_wellbeing"] == 0.0
    assert s["mean_wellbeing"] == whole["mean_wellbeing"] == round(sum(round(i / 3, 6) for i in range(300)) / 300, 6)
    assert (
        s["mean_wellbeing_60_300"]
        == whole["mean_wellbeing_60_300"]
        == round(sum(round(i / 3, 6) for i in range(60, 300)) / 240, 6)
    )


def test_a_run_without_homeostasis_says_why_it_has_no_wellbeing():
    import io

    from minibus.cli.up import print_summary

    out = io.StringIO()
    print_summary(
        {
            "steps": 5,
            "steps_recorded": 0,
            "initial_wellbeing": None,
            "mean_wellbeing": None,
            "final_deficits": {},
            "actions": {},
            "stimuli": {},
        },
        0.08,
        out=out,
    )
    text = out.getvalue()
    assert text.startswith("minibus: 5 steps in 0.08 s; no well-being recorded") and "homeostasis" in text
    assert "0 steps" not in text and "initial -" not in text  # what it said before


def test_a_run_whose_summary_missed_steps_says_how_many_it_recorded():
    # seen under a flood: "minibus: 288 steps in 72.33 s; ... mean over steps 60-300" for a
    # 300-step run (the line counted the steps recorded, the rest of it the steps run)
    import io

    from minibus.cli.up import print_summary

    base = {
        "initial_wellbeing": 59.4,
        "mean_wellbeing": 81.4,
        "mean_wellbeing_60_300": 85.6,
        "final_deficits": {"hunger": 1.0},
        "actions": {},
        "stimuli": {},
    }
    out = io.StringIO()
    print_summary({**base, "steps": 300, "steps_recorded": 288, "steps_heard": 288}, 72.33, out=out)
    first = out.getvalue().splitlines()[0]
    assert first.startswith("minibus: 300 steps in 72.33 s (288 of them heard); well-being initial 59.4")
    assert "mean over steps 60-300 85.6" in first
    out = io.StringIO()
    print_summary({**base, "steps": 300, "steps_recorded": 300, "steps_heard": 300}, 2.0, out=out)
    assert out.getvalue().startswith("minibus: 300 steps in 2.00 s; well-being initial 59.4")  # as before
    out = io.StringIO()  # a long real-time run: the trace keeps a window, every step was heard
    print_summary({**base, "steps": 6678, "steps_recorded": 3600, "steps_heard": 6678}, None, out=out)
    assert out.getvalue().startswith("minibus: 6678 steps; well-being")
