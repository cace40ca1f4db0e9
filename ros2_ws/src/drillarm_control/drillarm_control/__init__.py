"""ESO + LTV-MPC (OSQP) with friction feedforward, PID and ADRC baselines, their
configurations and the controller node. Imports nothing from drillarm_plant (import contract
in .importlinter); the offline loop and the tuner are in drillarm_sim."""
