name: occlusion
seed: 4
duration_s: 8.0
defects:
  occluder:
    fraction: 0.25
  illumination:
    gain_amplitude: 0.3
    offset_amplitude: 25.0
