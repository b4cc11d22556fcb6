# The paper's five experiments, and habituation and adaptation (docs/model.md §8). `minibus experiment NAME --set NAME.KEY=V`
# overrides any key here; robot parameters come from config/robot.yaml.
seed: 7

anticipation:            # paper §4.2, Fig. 4
  rounds: 150
  stimulus_time: 70.0    # s
  reward_time: 290.0     # s
  duration: 400.0        # s per round
  process: feeding       # the deficit the reward reduces (its action is the one trained)
  deficit: 50.0          # that deficit during every round; the others stay inactive
  shown_rounds: [1, 30, 70, 100]

timing:                  # paper §4.3, Fig. 5, with an on-time control
  rounds: 100
  process: feeding
  deficit: 50.0
  duration: 500.0
  stimulus_mean: 100.0   # s, normal, clipped to [stimulus_min, stimulus_max]
  stimulus_std: 25.0
  stimulus_min: 50.0
  stimulus_max: 150.0
  reward_mean: 300.0     # s, normal, clipped to [reward_min, reward_max]
  reward_std: 25.0
  reward_min: 250.0
  reward_max: 350.0
  draw: coupled          # coupled: one deviate places ST and RT (a fixed delay at random
                         # moments); independent: separate draws (delays spread by 35 s)
  delay_jitter: 0.0      # s, std of a normal added to a coupled reward time
  # test rounds: reward at ST + learned delay - early_advance / + 0 / + late_delay
  early_stimulus_time: 75.0
  early_advance: 80.0    # s, at least 60
  on_time_stimulus_time: 100.0
  late_stimulus_time: 60.0
  late_delay: 80.0       # s, at least 60
  dip_threshold: 0.05    # a dip is below -dip_threshold x the unexpected reward's burst
  burst_ratio: 0.3       # a burst above burst_ratio x the unexpected one is a surprise

users:                   # paper §4.4, Fig. 6
  rounds: 100
  process: entertainment # the user enables its action (play)
  deficit: 50.0
  duration: 450.0
  stimulus_min: 50.0     # s, uniform
  stimulus_max: 150.0
  reward_min: 250.0
  reward_max: 350.0
  caress_min: 2.0        # friendly user: reward +U(caress_min, caress_max)
  caress_max: 6.0
  hit_min: 2.0           # unfriendly user: reward -U(hit_min, hit_max)
  hit_max: 6.0

selection:               # paper §4.5, Fig. 7
  rounds: 1000
  epsilon: 0.3           # exploration while training
  stimulus_probability: 0.5  # each stimulus is available with this probability
  delay_min: 180.0       # s from stimulus to reward (>= 180, paper)
  delay_max: 300.0
  tail: 20.0             # s simulated after the reward so learning settles
  test_active_deficit: 60.0    # deficit levels of the frozen test trials (figure, metrics)
  test_inactive_deficit: 10.0
  test_stimulus_time: 50.0
  test_delay: 240.0
  test_duration: 400.0

wellbeing:               # paper §4.6, Fig. 8; every run is the whole robot (config/robot.yaml) in one process
  steps: 300
  train_rounds: 1000     # selection rounds to train a model when --model is not given
  initial_deficit: 50.0
  scenario: config/scenarios/cooperative.yaml   # the simulated user both users start from
  user_delay_min: 2.0    # s before the user brings the requested stimulus
  user_delay_max: 8.0
  user_patience: 20.0    # s a stimulus stays if Mini never takes it
  learning: true         # keep learning online during the run
  mean_from: 60          # well-being mean over steps [mean_from, steps)
  # Baselines (docs/model.md): trained, untrained, random positive weights and an oracle
  # (the arbiter's largest_deficit policy) on the same run seeds, with the paper's user and
  # with a user who shows several stimuli at once (the one asked for, and each other one
  # with offer_probability, one object on the RFID reader), comes visit_gap_min..max s
  # after the robot asks, and takes everything back once an action has finished.
  # 0 seeds: no baselines (the Fig. 8 run alone).
  seeds: 10
  offer_probability: 0.5
  visit_gap_min: 20.0    # s
  visit_gap_max: 40.0
  paper_min: 88.0        # pass: trained mean on the paper's protocol >= this
  min_advantage: 3.0     # pass: trained - random, several-stimuli user, >= this

habituation:             # φ, paper §3.3 (Eq. 11); not a figure of the paper
  train_rounds: 150
  process: feeding       # the tested stimulus/action (broccoli, eat)
  other: moisturising    # the other pairing (water, drink) of the inconsistent case
  deficit: 40.0          # both deficits held here; the others inactive (the pleasure
                         # of a reward, 1.4, has decayed 28 s after it)
  stimulus_time: 70.0    # s, training and first pairing
  reward_time: 290.0
  train_duration: 400.0
  repeat_gap: 29.0       # s after a reward: the repeated onset, inside the memory
  control_gap: 60.0      # s after a reward: outside the memory (control)
  expected_congruent: 0.75   # the paper's factors the measured ratios must match
  expected_inconsistent: 0.5
  tolerance: 0.05
  min_response: 0.5      # the unhabituated onset peak must be at least this

adaptation:              # "adaptation, learning, and anticipation" (§4.6); not a figure
  process: feeding       # the action that stops paying (eat: broccoli that no longer feeds);
                         # a process or an action name
  others: [entertainment]    # alternatives shown with it (their deficits active too)
  deficit: 50.0
  train_rounds: 150
  extinction_rounds: 150 # its effect is extinct_effect
  recovery_rounds: 200   # its effect is back
  recovery_stimuli: alone  # alone: its stimulus shown alone; all: with the alternatives
  stimulus_time: 70.0
  reward_time: 290.0
  duration: 400.0
  extinct_effect: 0.0
  learning: true         # false: the robot cannot adapt (the experiment fails)
  streak: 3              # a choice has changed after this many rounds in a row
  shown_rounds: [1, 10, 30, 100]   # extinction rounds drawn when the action was chosen
