name: conveyor
seed: 1
duration_s: 8.0
camera_motion:
  kind: static
object_motion:
  kind: conveyor
  velocity_mps: [0.03, 0.0, 0.0]
