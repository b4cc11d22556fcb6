# Mini's configuration. The model sections (processes, homeostasis, dopamine, arbiter,
# users) are read by minibus.model.config; the runtime adds robot_id, bus, services and
# adapters, which the model loader ignores. Every parameter of the model (docs/model.md)
# lives here; see minibus/model/config.py for the meaning and valid range of each key.

# Internal processes (docs/model.md §1, paper Table 3). One stimulus enables one action, which
# reduces this process's deficit by `effect` per step while it runs. `sensor` says which
# device perceives the stimulus and how (minibus/config/spec.py): a level below `below` (light),
# a `tag` on a tag reader (default: the stimulus's name), someone in front of a presence
# device (camera), a `gesture` on a touch device. `ask` is what Mini says asking for it;
# `expression` how Mini shows its action while it runs ({priority, commands: {resource:
# {command, params}}}, resources leds/eyes/speaker/motors; none: a happy face).
# Adding a process is a new entry here: its action's service, situations, channels and
# figures follow (README, "Adding a process").
processes:
  - {name: sleep,         deficit: fatigue, ideal: 0,   rate: 0.2,  stimulus: lights_off, action: sleep, effect: 8,
     sensor: {device: photosensor, below: 0.2, above: 0.3}, ask: "I'm sleepy, can you turn the lights off?",
     expression: {priority: 50, commands: {eyes: {command: close},
                                           speaker: {command: play_sound, params: {sound: snore, loop: true}}}}}
  - {name: feeding,       deficit: hunger,  ideal: 100, rate: -0.5, stimulus: broccoli,   action: eat,   effect: 10,
     sensor: {device: rfid}, ask: "I'm hungry, can I have some broccoli?",
     expression: {priority: 50, commands: {speaker: {command: play_sound, params: {sound: chewing, loop: true}},
                                           eyes: {command: show, params: {emotion: happy}}}}}
  - {name: moisturising,  deficit: thirst,  ideal: 100, rate: -0.5, stimulus: water,      action: drink, effect: 10,
     sensor: {device: rfid}, ask: "I'm thirsty, can I have some water?",
     expression: {priority: 50, commands: {speaker: {command: play_sound, params: {sound: drinking, loop: true}},
                                           eyes: {command: show, params: {emotion: happy}}}}}
  - {name: entertainment, deficit: boredom, ideal: 100, rate: -0.3, stimulus: user,       action: play,  effect: 6,
     sensor: {device: camera}, ask: "I'm bored, will you play with me?",
     expression: {priority: 50, commands: {speaker: {command: play_music, params: {track: play, loop: true}},
                                           motors: {command: dance, params: {speed: 0.5}},
                                           eyes: {command: show, params: {emotion: excited}}}}}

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
  # reward: it ends on the step its action is over (docs/model.md §3, the literal reading).
  # Only `horizon` gives the paper's Fig. 5a dip after an early reward (docs/model.md §3).
  trace_end: horizon
  # With trace_end: horizon, whether the first reward of a trace closes its current
  # microstate (the trace goes on from the next one): a reward at any delay is then
  # predicted away (docs/model.md §3). false keeps the onset's 20 s grid, on which a
  # reward falling inside a microstate stays a surprise however often it comes.
  reward_closes_microstate: true
  # whole: the microstate a reward closes enters the eligibility trace as a whole one,
  # however little of it had elapsed; elapsed: only its steps (a reward 1 s after a
  # microstate boundary then stays 37 % of a surprise after 100 rounds; docs/model.md §4)
  closed_microstate_trace: whole
  # How the eligibility trace forgets (Eq. 7). microstate: lambda per microstate
  # (lambda**(dt/micro_t) per step), so credit reaches back one microstate per trial and
  # learning has the paper's pace; step: lambda per step (docs/model.md §4).
  trace_decay: microstate
  # Weight of the features entering the trace each step (Eq. 7). tau_delta: dt/tau_delta,
  # the 1/τδ of Eq. 7; unit: 1, learns twice as fast, noisier in selection (14/15 at
  # seeds 7 and 11) and forgets an unfriendly user quickly (docs/model.md §4, §10).
  trace_input: tau_delta

arbiter:
  # own_deficit: an action is a candidate when its stimulus is perceived and its own
  # process's deficit is active (paper §2.3); any_deficit: any active deficit will do
  candidates: own_deficit
  margin: 0.5            # a challenger must beat the running action's motivation by this
  exploration: epsilon   # epsilon (epsilon-greedy) or softmax
  epsilon: 0.1           # exploration probability online
  temperature: 1.0       # softmax temperature (exploration: softmax)

users:
  default_beta: 1.0      # preference of an unknown user for every stimulus

# ---------------------------------------------------------------------------------------
# The runtime (minibus.config.runtime): robot id, bus, supervision policy, clock and services.

robot_id: mini

bus:
  mode: embedded               # embedded router in `minibus up`; client/peer towards zenohd
  endpoint: tcp/127.0.0.1:7447
  multicast_scouting: false

supervisor:
  max_restarts: 5              # restarts allowed within `window` seconds, then give up
  window: 60
  backoff_initial: 0.5         # seconds before the first restart, doubling up to backoff_max
  backoff_max: 10
  stop_grace: 5                # seconds a service has to stop before SIGKILL
  health_period: 1.0
  watchdog: 10                 # a child silent (no heartbeat) this long is killed and restarted
  isolate: [devices]           # groups given up alone when they keep crashing (the robot runs on degraded)

# Bounded trust (minibus/bus/trust.py): what every service refuses, counted in `minibus list`.
trust:
  step_window: 300             # a message's step within this many steps of the service's clock step
  max_payload: 65536           # bytes, checked before decoding
  max_reward: 100.0            # |feedback reward|, and a step's total
  max_intensity: 1000000.0     # |motivation intensity|, |dopamine values|
  stimulus_rate: 5.0           # injected stimuli a second per source (burst stimulus_burst)
  stimulus_burst: 10
  feedback_rate: 5.0           # feedback messages a second per source (burst feedback_burst)
  feedback_burst: 10
  preview_rate: 2.0            # real time: previews the arbiter acts on, a second (pause/resume)
  preview_burst: 4

# Prometheus metrics of every service, the well-being and deficits, the step's phases
# (minibus/observe/metrics.py): enabled: true, or `minibus up --metrics PORT`, serves /metrics.
metrics: {enabled: false, host: 127.0.0.1, port: 9464}

clock:                         # dt: the model's (homeostasis.dt = dopamine.dt); a clock.dt must agree
  ack_timeout: 2.0
  startup_timeout: 60.0
  max_resends: 30              # sim: resends of one tick before the run fails

# Every service: an importable class, its params, and the group (child process) it runs
# in. The phase of each step a service works in and whether the clock waits for it come
# from its class (docs/runtime.md). To run on the real robot, swap each device's mock
# adapter for the real one shown below it, and disable the simulated user.
services:
  # hardware adapters (phase SENSE for sensors; actuators follow actuator/<kind>)
  - {name: photosensor, class: services.sensors:SensorService, group: devices,
     params: {device: photosensor, adapter: hardware_adapters.mock.photosensor:MockPhotosensor}}
  #  params: {device: photosensor, adapter: hardware_adapters.real.photosensor:IioPhotosensor,
  #           adapter_params: {path: "/sys/bus/iio/devices/iio:device0/in_illuminance_raw", max_raw: 4095}}
  - {name: rfid, class: services.sensors:SensorService, group: devices,
     params: {device: rfid, adapter: hardware_adapters.mock.rfid:MockRfid}}
  #  params: {device: rfid, adapter: hardware_adapters.real.rfid:SerialRfid,
  #           adapter_params: {path: /dev/ttyUSB0, tags: {"0A1B2C3D4E": broccoli, "5F6E7D8C9B": water}}}
  - {name: camera, class: services.sensors:SensorService, group: devices,
     params: {device: camera, adapter: hardware_adapters.mock.camera:MockCamera}}
  #  params: {device: camera, adapter: hardware_adapters.real.camera:OpenCVCamera,  # pip install -e '.[vision]'
  #           adapter_params: {source: 0, fps: 5, hits: 2, window: 3, stale_after: 3.0}}
  #  or a face recogniser's feed: adapter: hardware_adapters.real.camera:FaceFeedCamera,
  #           adapter_params: {path: /run/mini/faces.jsonl, stale_after: 10.0}
  - {name: touch, class: services.sensors:SensorService, group: devices,
     params: {device: touch, adapter: hardware_adapters.mock.touch:MockTouch}}
  #  params: {device: touch, adapter: hardware_adapters.real.touch:EvdevTouch,
  #           adapter_params: {path: /dev/input/event3, keys: {330: caress}, axes: {24: hit}, scale: 0.1}}
  - {name: leds, class: services.actuators:ActuatorService, group: devices,
     params: {kind: leds, adapter: hardware_adapters.mock.actuators:MockLeds}}
  - {name: eyes, class: services.actuators:ActuatorService, group: devices,
     params: {kind: eyes, adapter: hardware_adapters.mock.actuators:MockEyes}}
  - {name: speaker, class: services.actuators:ActuatorService, group: devices,
     params: {kind: speaker, adapter: hardware_adapters.mock.actuators:MockSpeaker}}
  #  params: {kind: speaker, adapter: hardware_adapters.real.espeak:EspeakSpeaker,  # apt-get install espeak-ng
  #           adapter_params: {voice: en, speed: 160}}
  #  or a command per sound: adapter: hardware_adapters.real.speaker:CommandSpeaker,
  #           adapter_params: {command: [aplay, "sounds/{sound}.wav"], timeout: 30}
  - {name: motors, class: services.actuators:ActuatorService, group: devices,
     params: {kind: motors, adapter: hardware_adapters.mock.actuators:MockMotors}}

  # the simulated user (mock side): brings what Mini asks for; see config/scenarios/
  - {name: simuser, class: services.simuser:SimulatedUser, group: world,
     params: {scenario: config/scenarios/cooperative.yaml}}

  # perception and the user-adaptive system
  - {name: perception, class: services.perception:PerceptionService, group: perception}
  - {name: users, class: services.users:UserProfiles, group: perception,
     params: {directory: config/users}}

  # internal state, dopamine, decision
  - {name: homeostasis, class: services.homeostasis:HomeostasisService}
  - {name: dopamine, class: services.dopamine:DopamineService, params: {checkpoint_every: 30}}
  - {name: arbiter, class: services.arbiter:ArbiterService, params: {resume_window: 10}}

  # actions: one services.actions:ActionService per process's action (named after it, group
  # actions) is derived from `processes`; list one here only to change its params, e.g.
  # - {name: eat, class: services.actions:ActionService, group: actions, params: {action: eat, ask_every: 5}}

  # expression and idle motion (blinking, breathing)
  - {name: expression, class: services.expression:ExpressionManager, group: hri}
  - {name: idle_motion, class: services.idle_motion:IdleMotionManager, group: hri,
     params: {sleep_action: sleep}}  # the action during which Mini's eyes stay closed

  # the live view in Foxglove (what `minibus view` runs): uncomment to serve the bus on
  # ws://127.0.0.1:8765 while the robot runs; layout: config/foxglove/minibus-layout.json
  # - {name: foxglove, class: minibus.observe.view:FoxgloveView,
  #    params: {host: 127.0.0.1, port: 8765}}
