# The paper's first experiment (EKF accuracy) as the paper ran it: the robot is jogged from the
# teach pendant, so the camera's twist is piecewise constant (one axis at a time: 3 cm/s or 5 deg/s
# for 1.5 s, a 0.5 s rest, then the same jog back), in front of a fixed planar target. The loop is
# open (v_c = 0 enters the EKF): the estimated v_d must follow the camera's own motion, a filtered,
# slightly lagging version of the velocity steps (Fig. 3). Rendered with the usual RGB-D defects,
# tracked with the ZNCC tracker, paper covariances.
#
#   vscli estimate configs/paper_exp1_pendant.yaml --out reports/paper_exp1_pendant
#
# configs/paper_exp1.yaml replays a hand-held trajectory instead (smooth, not piecewise constant).
model: exact
features: tracked
# the paper's values: Γ = diag(5 I3, 20 I3)·1e-7, Σ = 1e-9 I, X = 1e-7 I
gamma: [5.0e-7, 5.0e-7, 5.0e-7, 2.0e-6, 2.0e-6, 2.0e-6]
sigma: 1.0e-9
chi: 1.0e-7
scene:
  name: paper_exp1_pendant
  seed: 1
  fps: 30
  duration_s: 15
  camera_motion:
    kind: pendant
    distance_m: 0.5
    pendant_speed_mps: 0.03
    pendant_rate_deg_s: 5.0
    pendant_jog_s: 1.5
    pendant_pause_s: 0.5
    commanded: false      # open loop: no camera_twist, v_c = 0, v_d is the whole relative twist
  object_motion:
    kind: static
