"""The dopamine decision model of Maroto-Gómez et al. (2024): pure, seeded numpy, no bus.

``config``       the model sections of config/robot.yaml (pydantic), ``SECTION.KEY=VALUE``
                 overrides; ``load_model_config(path, overrides)``.
``homeostasis``  internal processes, deficits, well-being (docs/model.md §1).
``dopamine``     ``DopamineEngine``: channels, traces, value, dopamine, learning, pleasure,
                 habituation, discount (§2-6), driven one step at a time.
``trials``       ``run_trials``: many single-trace trials side by side (bulk training).
``arbiter``      ``Arbiter``: candidates, motivation, hysteresis, exploration (§7).
``persistence``  atomic ``.npz`` save/load with format version and name checks (§9).

docs/model.md states each of the paper's equations, the reading implemented here and
every departure from the printed text; the readings are configurable
(``dopamine.trace_end``, ``reward_closes_microstate``, ``closed_microstate_trace``,
``trace_decay``, ``trace_input``, ``arbiter.candidates``).
"""
