# Mini's configuration. The model sections (processes, homeostasis, dopamine, arbiter,
# users) are read by minibus.model.config; the runtime adds robot_id, bus, services and
# adapters, which the model loader ignores. Every parameter of /work/shared/MODEL.md
# lives here; see minibus/model/config.py for the meaning and valid range of each key.

# Internal processes (MODEL.md §1, paper Table 3). One stimulus enables one action, which
# reduces this process's deficit by `effect` per step while it runs. Adding a process is
# a new entry here: situations, channels and figures follow.
processes:
  - {name: sleep,         deficit: fatigue, ideal: 0,   rate: 0.2,  stimulus: lights_off, action: sleep, effect: 8}
  - {name: feeding,       deficit: hunger,  ideal: 100, rate: -0.5, stimulus: broccoli,   action: eat,   effect: 10}
  - {name: moisturising,  deficit: thirst,  ideal: 100, rate: -0.5, stimulus: water,      action: drink, effect: 10}
  - {name: entertainment, deficit: boredom, ideal: 100, rate: -0.3, stimulus: user,       action: play,  effect: 6}

homeostasis:
  dt: 1.0                      # s per step
  activation_threshold: 20.0   # a deficit is active when d > threshold
  initial_deficit: 50.0        # every deficit at start (the paper's Fig. 8 starts at 50)

dopamine:
  dt: 1.0                # s per step (must equal homeostasis.dt)
  micro_t: 20.0          # s, microstate duration (complete serial compound)
  horizon: 600.0         # s, trace length; K = ceil(horizon / micro_t) microstates
  tau: 20.0              # s, expected-reward time constant (Eq. 4)
  tau_delta: 2.0         # s, reward-dopamine time constant (Eq. 5)
  lambda: 0.75           # eligibility retention (Eq. 7)
  alpha_v: 0.03          # learning rate (Eq. 6)
  s: 0.1                 # pleasure scale (Eq. 8)
  k: 0.05                # pleasure decay per step (Eq. 8)
  vmax: 100.0            # gamma = 1 + d / vmax (Eq. 9)
  eta: 0.995             # time discount per second (Eq. 11)
  phi_congruent: 0.75    # same stimulus within the memory window after a reward
  phi_inconsistent: 0.5  # another stimulus within that window
  memory_window: 30.0    # s a reward's stimulus is remembered
  # When a trace ends. horizon: it runs for `horizon` s after the onset whatever happens
  # (a new onset of the stimulus, or an episode abandoned before any reward, ends it);
  # reward: it ends on the step its action is over (MODEL.md §3 read literally). Only
  # `horizon` gives the paper's Fig. 5a dip after an early reward (benchmarks/README.md).
  trace_end: horizon

arbiter:
  margin: 0.5            # a challenger must beat the running action's motivation by this
  exploration: epsilon   # epsilon (epsilon-greedy) or softmax
  epsilon: 0.1           # exploration probability online
  temperature: 1.0       # softmax temperature (exploration: softmax)

users:
  default_beta: 1.0      # preference of an unknown user for every stimulus
