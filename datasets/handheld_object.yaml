name: handheld_object
seed: 2
duration_s: 10.0
camera_motion:
  kind: static
object_motion:
  kind: handheld
  start_s: 2.0
