# Relative paths are read from the working folder: run from the repository root.
name: replay_fr1_xyz
seed: 3
duration_s: 15.0
camera_motion:
  kind: replay
  trajectory: ../shared/data/trajectories/freiburg1_xyz-groundtruth.txt
object_motion:
  kind: static
