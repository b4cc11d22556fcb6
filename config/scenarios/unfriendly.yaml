# An unfriendly user (the paper's §4.4): brings what Mini asks for, but hits it while it plays.
name: unfriendly
brings: all
delay_min: 2.0
delay_max: 8.0
hold_max: 60.0
attitude: unfriendly
touch_prob: 0.5
touch_intensity: [0.5, 1.0]
user_id: ben
present: false
