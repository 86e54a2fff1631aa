# Paper experiment 2 (MODEL.md section 6): approach along the reference with t_f = 6 s, then the
# object is moved by hand (translation and rotation). Tracker in the loop, EKF on. Run it a second
# time with --set controller.use_ekf=false for the paper's comparison (the RMSE bound during the
# perturbation is about 2.5 times higher without the EKF).
duration_s: 16.0
seed: 0
fps: 30.0
robot:
  kind: iiwa7
  velocity_lag_s: 0.01     # the real arm is not a perfect velocity generator (spurious v_d)
  control_rate_hz: 1000.0
task:
  start:
    position_m: [0.06, -0.04, 0.55]
    rotation_deg: [8.0, -6.0, 25.0]
  goal:
    position_m: [0.0, 0.0, 0.35]
    rotation_deg: [0.0, 0.0, 0.0]
object:
  motion: handheld
  start_s: 7.0             # one second after the approach ends
  ramp_s: 1.0
  amplitude_m: [0.03, 0.03, 0.02]           # a person moving a bottle: a few cm ...
  rotation_amplitude_deg: [5.0, 5.0, 8.0]   # ... and a few degrees, below 0.5 Hz
  frequency_hz: 0.4
features:
  source: tracker
  defects:
    noise_sigma: 2.0        # image noise (grey levels)
    depth_noise_k: 0.004    # RealSense-like depth noise, ~0.5 mm at 0.35 m
    depth_holes_fraction: 0.02
controller:
  kind: proposed
  use_ekf: true
  t_f: 6.0
  gain:
    beta: 0.05              # landing: x = λT ≈ 0.05 once the RMSE is below e_L
    e_L: 0.003
    e_H: 0.03
    noise_level: 0.002
