# The paper's experiment 2 over 10 seeds: EKF on and off (20 runs), tracker in the loop.
# The paper reports from one run each way that the RMSE bound during the hand-held perturbation is
# "about 2.5 times higher" without the EKF; here every seed (a different hand motion and noise) gives
# its own ratio, and `vscli report` on the batch folder shows them with mean ± std.
#   vscli batch configs/sweep_paper_exp2.yaml --out reports/sweep_paper_exp2 --jobs 1
#   vscli report reports/sweep_paper_exp2 --out reports/sweep_paper_exp2/report
# (about 20 x 20 s on one core; see docs/simulation.md for the measured ratios)
kind: simulate
base: paper_exp2.yaml
grid:
  controller.use_ekf: [true, false]
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
