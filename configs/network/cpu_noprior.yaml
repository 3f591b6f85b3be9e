# The cpu config without the ground-plane depth prior: paper-faithful pose-only lifting
# on the small backbone (the ablation's reference row).
name: cpu_noprior
backbone: small
backbone_widths: [16, 24, 48, 64]
backbone_blocks: [1, 1, 1]
fpn_channels: 48
image_width: 320
image_height: 96
lift_stride: 4
depth_min: 2.0
depth_max: 28.0
depth_bins: 131
depth_spacing: linear
c_pv: 32
depth_prior: none
x_min: 0.0
x_max: 25.6
y_min: -12.8
y_max: 12.8
cell: 0.4
block: 8
tau: 0.01
window_m: 6.4
