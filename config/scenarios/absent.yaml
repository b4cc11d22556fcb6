# Nobody is there: Mini's requests are never answered, the lights stay on.
name: absent
brings: []
attitude: friendly
touch_prob: 0.0
present: false
