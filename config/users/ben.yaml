# Ben plays a lot with Mini and does not care much for feeding it; lights_off is left
# out on purpose: it gets the service's default_beta.
{user_id: ben, name: Ben, beta: {broccoli: 0.8, water: 1.0, user: 1.6}}
