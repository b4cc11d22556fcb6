# Ana likes broccoli: her presence makes the eat channel's pleasure larger (β, Eq. 8).
{user_id: ana, name: Ana, beta: {broccoli: 1.5, water: 1.0, user: 1.2, lights_off: 1.0}}
