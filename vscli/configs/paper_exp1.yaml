# The paper's first experiment (EKF accuracy), reproduced on a synthesised sequence.
#
# The paper opens the loop (v_c = 0 enters the EKF), keeps the object fixed and moves the robot by
# hand; the estimated v_d must follow the camera's own motion, a filtered, slightly lagging version
# of it (Fig. 3). Here the camera replays a real hand-held trajectory (TUM freiburg1_xyz, motion
# capture at 100 Hz) in front of a fixed planar target, the sequence is rendered with the usual
# RGB-D defects, tracked with the ZNCC tracker, and the filter runs with the paper's covariances.
#
#   vscli estimate configs/paper_exp1.yaml --out reports/paper_exp1        (from the repository root)
#   vscli estimate configs/paper_exp1.yaml --set features=ideal ...          (ideal features + X noise)
#   vscli estimate configs/paper_exp1.yaml --model euler ...                 (the forward-Euler baseline)
#
# The same sequence can be written to disk with `vscli dataset synth` from the `scene:` section
# below (then `vscli track` it and pass the tracking run folder to `vscli estimate`).
model: exact
features: tracked
# the paper's values: Γ = diag(5 I3, 20 I3)·1e-7, Σ = 1e-9 I, X = 1e-7 I
gamma: [5.0e-7, 5.0e-7, 5.0e-7, 2.0e-6, 2.0e-6, 2.0e-6]
sigma: 1.0e-9
chi: 1.0e-7
scene:
  name: paper_exp1
  seed: 1
  fps: 30
  duration_s: 15
  camera_motion:
    kind: replay
    trajectory: ../shared/data/trajectories/freiburg1_xyz-groundtruth.txt
    distance_m: 0.5
    scale: 0.5
    rotation_scale: 0.2
    commanded: false      # open loop: no camera_twist, v_c = 0, v_d is the whole relative twist
  object_motion:
    kind: static
