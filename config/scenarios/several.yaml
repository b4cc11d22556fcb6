# A busy user (the well-being experiment's "several" variant, docs/model.md §8): comes
# 20..40 s after Mini asks, bringing what it asked for and, unasked, each other stimulus
# with probability 0.5 (one object on the RFID reader), and takes everything away once
# an action has finished. Mini's choice among what is shown decides what it gets.
name: several
brings: all
delay_min: 20.0
delay_max: 40.0
hold_max: 60.0
patience: 20.0
offer_probability: 0.5
take_back: all
attitude: friendly
touch_prob: 0.3
touch_intensity: [0.5, 1.0]
user_id: ana
present: false
dark_level: 0.05
light_level: 0.8
