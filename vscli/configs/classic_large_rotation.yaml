# A start pose with a large rotation: the target is seen rotated by 180 deg about the optical axis.
# The classic constant-gain 3D point servo (--set controller.kind=classic) is stuck in a local
# minimum there (L^† e has no rotation part by symmetry: it only translates and stops ~14 cm off);
# the proposed controller follows its reference trajectory and converges.
duration_s: 12.0
seed: 0
robot:
  kind: iiwa7
task:
  start:
    position_m: [0.0, 0.0, 0.45]
    rotation_deg: [0.0, 0.0, 180.0]
  goal:
    position_m: [0.0, 0.0, 0.35]
    rotation_deg: [0.0, 0.0, 0.0]
object:
  motion: static
features:
  source: ideal
controller:
  kind: proposed
  t_f: 8.0                 # 180 deg in 8 s peaks at 0.74 rad/s, within robot.w_max = 0.8
  classic_gain: 1.0        # classic: λ = 1/s (λT = 0.033)
