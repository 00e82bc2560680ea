"""The rig as one state-space model: body specific force, body rate and each disc's bias as
states, each disc's reading as the physics gives it. `smoother` (offline) and `kalman` (live,
fixed lag) are built on it; see docs/estimators.md, "The state-space model"."""
