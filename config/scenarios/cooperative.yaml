# A cooperative, friendly user (the paper's Fig. 8): brings whatever Mini asks for after
# 2..8 s, takes it away when Mini is done, caresses Mini while it plays.
name: cooperative
brings: all
delay_min: 2.0
delay_max: 8.0
hold_max: 60.0
attitude: friendly
touch_prob: 0.3
touch_intensity: [0.5, 1.0]
user_id: ana
present: false
dark_level: 0.05
light_level: 0.8
