"""The dopamine decision model of Maroto-Gómez et al. (2024): pure, seeded numpy, no bus.

Modules (each docstring lists its public API):

``config``       the model sections of config/robot.yaml (pydantic), ``SECTION.KEY=VALUE``
                 overrides; ``load_model_config(path, overrides)``.
``homeostasis``  internal processes, deficits, well-being (MODEL.md §1).
``dopamine``     ``DopamineEngine``: channels, traces, value, dopamine, learning, pleasure,
                 habituation, discount (§2-6), driven one step at a time.
``trials``       ``run_trials``: many single-trace trials side by side (bulk training).
``arbiter``      ``Arbiter``: candidates, motivation, hysteresis, exploration (§7).
``persistence``  atomic ``.npz`` save/load with format version and name checks (§9).

Readings fixed here beyond MODEL.md (each is configurable where it is a choice):

* ``dopamine.trace_end`` (default ``horizon``): a trace runs for its whole horizon after
  the onset; the reward does not end it (a new onset of the stimulus, or an episode
  abandoned before any reward, does). MODEL.md §3 read literally (``reward``: the trace
  ends on the step the action is over, ``x(RT) = 0``) learns every experiment except one
  property: with it an early reward is never followed by a dip (timing test, early
  ``min_after_reward`` = +6.5e-13 at seed 7), because nothing is expected after the
  trace ends. With ``horizon`` the representation keeps running past an early reward and
  the value drops where rewards usually come, giving the paper's Fig. 5a (dip −0.44 at
  seed 7, −0.13 to −0.73 over seeds 1-4), and the other measured numbers move closer to
  MODEL.md's prototypes (users onset +1.62/−1.76 against +1.8/−2.1; ``reward``:
  +1.05/−1.10). ``Δ`` is frozen at ``RT − ST`` from the reward on in both modes.
* ``dopamine.reward_closes_microstate`` (default ``false``): on the onset's 20 s grid a
  reward that falls inside a microstate shares it with the steps before it, so the value
  cannot drop exactly at the reward and the reward response is never predicted away
  (ST=120, RT=330: reward peak 3.14 in round 1 and still 3.14 in round 100, while the
  stimulus peak grows to 6.1; the default protocols put RT − ST on the grid or draw it at
  random, and every MODEL.md §8 property holds). With ``true`` the first reward opens the
  next microstate: the same case falls to 0.52 by round 100, and all five experiments
  still pass (seed 7: timing early dip −0.39, late dip −0.84; users +1.56/−1.69;
  selection 15/15; well-being 88.8), but every selection trial then has its own
  feature sequence, the closed-form batch does not apply and 1000 training rounds take
  ~15 s instead of ~1 s; hence the default.
* ``V(t−1)`` is the value read at the previous step (before that step's update) and kept
  as state; the trace is ``e(t) = λ e(t−1) + x(t−1)`` (MODEL.md §4). Weights stay bounded
  over 1000 rounds (tests), with some overshoot of the onset weight above the reward
  (18.6 for a reward of 15) from the onset burst's own low-passed tail.
* A trace belongs to the channel of the situation at its onset; the motivation of an
  action reads the current situation's channel at the trace's microstate (microstate 0
  when no trace is live). A slot re-bound to another channel restarts its running state.
* φ: the stimulus of the most recent reward is remembered for ``memory_window`` s; an
  onset of the same stimulus gets ``phi_congruent`` (0.75), of another one
  ``phi_inconsistent`` (0.5): the paper's numbers, not its sentence that congruent
  combinations have "the more substantial effect".
* The reward of a channel is ``Σ Δd·γ`` with ``γ = 1 + d/vmax`` computed from the deficit
  before the step, plus any signed external reward; only the deficit part gives pleasure.
"""
