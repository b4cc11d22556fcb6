# The paper's experiments (docs/model.md §8). `minibus experiment NAME --set NAME.KEY=V`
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

wellbeing:               # paper §4.6, Fig. 8
  steps: 300
  train_rounds: 1000     # selection rounds to train a model when --model is not given
  initial_deficit: 50.0
  user_delay_min: 2.0    # s before the user brings the requested stimulus
  user_delay_max: 8.0
  learning: true         # keep learning online during the run
  mean_from: 60          # well-being mean over steps [mean_from, steps)
