# The mood service's entry: add it to `services:` of config/robot.yaml (the test merges
# it into the shipped config), then, from the repository root:
#   minibus up --sim --steps 20 --record run.mcap && minibus info run.mcap
#   minibus up   (real time)   and, in another shell:   minibus echo mood
services:
  - {name: mood, class: examples.mood:MoodService, params: {gain: 1.0}}
