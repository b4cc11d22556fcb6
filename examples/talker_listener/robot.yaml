# A talker and a listener with a message and a key of their own (examples/talker_listener).
# From the repository root:
#   minibus up --sim --steps 10 --log-level info --config examples/talker_listener/robot.yaml
#   minibus up --config examples/talker_listener/robot.yaml     (real time), then
#   minibus echo chat --config examples/talker_listener/robot.yaml   (another shell)
robot_id: chatty
bus:
  mode: embedded
  endpoint: tcp/127.0.0.1:7447
clock:
  dt: 1.0
services:
  - {name: talker, class: examples.talker_listener:Talker, params: {word: hello}}
  - {name: listener, class: examples.talker_listener:Listener}
