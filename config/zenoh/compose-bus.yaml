# The demo robot of config/demo.yaml, with its services in client mode towards the Zenoh
# router of docker/compose.yaml (service `zenoh`). `minibus up` opens a client session
# (no embedded router) in bus mode `client`. Copy and extend with your services.
robot_id: demo
bus:
  mode: client
  connect: [tcp/zenoh:7447]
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
    class: minibus.demo:Talker
    stepped: true
    params: {word: hello}
  - name: listener
    class: minibus.demo:Listener
    stepped: true
    params: {log_every: 5}
