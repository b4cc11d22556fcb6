# A sound-level meter on its own (examples/adapter/sound.py): a new device kind and the
# sensor service that reads it. From the repository root:
#   minibus up --sim --steps 20 --record run.mcap --config examples/adapter/robot.yaml
#   minibus info run.mcap        (the `sensor/microphone` channel: LightReading levels)
robot_id: ears
bus:
  mode: embedded
  endpoint: tcp/127.0.0.1:7447
clock:
  dt: 1.0
devices:
  microphone: {sense: level, mock: "examples.adapter:SignalSoundLevel"}
services:
  - {name: microphone, class: services.sensors:SensorService,
     params: {device: microphone, adapter: "examples.adapter:SignalSoundLevel",
              adapter_params: {period: 4.0, loud: 0.8, quiet: 0.1}}}
  # the real meter instead: a file some pipeline keeps writing the level into, in dB
  #  params: {device: microphone, adapter: "examples.adapter:FileSoundLevel",
  #           adapter_params: {path: /run/mini/sound_db, floor_db: 30, ceiling_db: 90}}
