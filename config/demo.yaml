# Two trivial services talking over the embedded router (the foundation's demo).
#   minibus up --config config/demo.yaml            real time, 1 tick per second, Ctrl-C stops
#   minibus up --config config/demo.yaml --sim --steps 20
robot_id: demo
bus:
  mode: embedded
  endpoint: tcp/127.0.0.1:7447
supervisor:
  max_restarts: 5
  window: 60
  backoff_initial: 0.5
  backoff_max: 10
  stop_grace: 5
clock:
  dt: 1.0
services:
  - name: talker
    class: minibus.testing.demo:Talker
    stepped: true
    params: {word: hello}
  - name: listener
    class: minibus.testing.demo:Listener
    stepped: true
    params: {log_every: 5}
