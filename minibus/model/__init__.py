"""The dopamine decision model of Maroto-Gómez et al. (2024): pure, seeded numpy, no bus.

Modules (each docstring lists its public API):

``config``       the model sections of config/robot.yaml (pydantic), ``SECTION.KEY=VALUE``
                 overrides; ``load_model_config(path, overrides)``.
``homeostasis``  internal processes, deficits, well-being (docs/model.md §1).
``dopamine``     ``DopamineEngine``: channels, traces, value, dopamine, learning, pleasure,
                 habituation, discount (§2-6), driven one step at a time.
``trials``       ``run_trials``: many single-trace trials side by side (bulk training),
                 with a closed form (one cached affine map per feature sequence).
``arbiter``      ``Arbiter``: candidates, motivation, hysteresis, exploration (§7).
``persistence``  atomic ``.npz`` save/load with format version and name checks (§9).

docs/model.md states each of the paper's equations, the reading implemented here, every
departure from the printed text and the measured reason for it. The choices that are
readings rather than the paper's text are configurable (``dopamine.trace_end``,
``dopamine.reward_closes_microstate``, ``dopamine.closed_microstate_trace``,
``dopamine.trace_decay``, ``dopamine.trace_input``, ``arbiter.candidates``);
docs/model.md §10 gives the numbers measured with each.
"""
