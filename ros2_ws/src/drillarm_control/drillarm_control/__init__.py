"""ESO + LTV-MPC (OSQP) with friction feedforward, PID and ADRC baselines, offline
simulator, PSO tuning and the controller node."""
