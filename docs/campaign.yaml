# The randomized campaign (docs/campaign.md): 12 robots (3 shipped, 9 random of 2 to 8 wheels) x 28 random
# trajectories drawn for each (every path type and orientation mode, 10 % too fast on purpose) x 2 targets x
# 3 conditions = 2016 runs. On mujoco the lags are not applied (its servos have their own dynamics).
robots: [mpo700, tri3, duo2, {random: {count: 9, wheels: [2, 8], seed: 11}}]
trajectories: [{random: {count: 28, seed: 7, size: [0.3, 1.0], infeasible: 0.1, max_duration: 25}}]
solvers: [clarabel-rti]
controllers: [nmpc]
targets: [sim, mujoco]
conditions:
  ideal: {}
  realistic: {steer_lag: 0.05, drive_lag: 0.05, latency: 1, noise_steering: 0.002, noise_drive: 0.005}
  harsh: {steer_lag: 0.1, drive_lag: 0.1, latency: 2, noise_position: 0.001, noise_heading: 0.002, noise_steering: 0.005, noise_drive: 0.01}
seeds: [1]
