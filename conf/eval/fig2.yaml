# Fig. 2(e, f) protocol: noise 0..100% on both test maps, 1e5 trials of length 50, gamma = 1.
maps: [test1, test2]      # shipped names or paths to ASCII maps
noise_levels: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
noise_draws: 10           # noise maps per (map, level); error bars = between-draw SE
noise:
  amplitude: 0.2          # noised cells get U[0, 0.2] (paper)
  mode: uniform           # uniform: replace phi2 | additive: phi2 + U[0, amplitude]
  pool: free              # free: non-bad cells may be noised | all: every cell
num_trials: 100000        # per (map, level), split evenly over the draws (paper: 1e5)
trial_length: 50          # <= planner.horizon
start: free               # trial start states: free (non-bad cells) | uniform
figure_noise_levels: [0.0, 0.5, 1.0]
