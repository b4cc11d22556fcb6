# An unfriendly user (the paper's §4.4): brings what Mini asks for, comes by on their own
# every minute, and hits Mini hard while it plays — harder than playing relieves boredom,
# so Mini learns to decline to play with this user.
name: unfriendly
brings: all
delay_min: 2.0
delay_max: 8.0
hold_max: 60.0
attitude: unfriendly
touch_prob: 0.8
touch_intensity: [20.0, 40.0]
user_id: ben
present: false
visit_every: 60.0
visit_stay: 20.0
