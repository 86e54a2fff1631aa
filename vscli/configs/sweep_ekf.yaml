# EKF on/off x three object speeds x two seeds (12 runs) on the simulate kind.
# The iiwa 7 approaches the target along the reference (t_f = 4 s); from 4.5 s the object moves
# on a conveyor at 1, 2 or 4 cm/s. With the EKF estimate in the command (24) the feature error
# stays lower (the paper's experiment 2). Run:  vscli batch configs/sweep_ekf.yaml --out reports/sweep_ekf -j 2
# then:  vscli report reports/sweep_ekf --out reports/sweep_ekf/report
kind: simulate
base:
  duration_s: 12.0
  robot:
    kind: iiwa7
  features:
    source: ideal
    noise_m: 0.0003
  object:
    motion: conveyor
    start_s: 4.5
  controller:
    kind: proposed
    t_f: 4.0
grid:
  controller.use_ekf: [true, false]
  object.velocity_mps:
    - [0.01, 0.0, 0.0]
    - [0.02, 0.0, 0.0]
    - [0.04, 0.0, 0.0]
seeds: [1, 2]
