# CPU config: small ResNet-style backbone, 320x96 input (half the simulator's 640x192),
# stride-4 lifting, 0.2 m depth bins over 2-28 m, ground-plane depth prior, 64x64 BEV at 0.4 m.
# Chosen so forward motion is resolvable: 0.4 m cells, 0.2 m depth bins and a stride-4 lift resolve a
# 10 Hz step that 0.8 m cells and bins do not (docs/network.md, "Configs").
name: cpu
backbone: small
backbone_widths: [16, 24, 48, 64]
backbone_blocks: [1, 1, 1]
fpn_channels: 48
norm: batch
image_width: 320
image_height: 96
lift_stride: 4
depth_min: 2.0
depth_max: 28.0
depth_bins: 131
depth_spacing: linear
c_pv: 32
depth_prior: ground
depth_prior_sigma_rel: 0.05
depth_prior_strength: 1.0
depth_prior_learnable: true
x_min: 0.0
x_max: 25.6
y_min: -12.8
y_max: 12.8
cell: 0.4
unet_widths: [8, 16, 32, 64, 128]
desc_dim: 248
block: 8
tau: 0.01
tau_learnable: true   # deviation from the paper's fixed 0.01: lets matches interpolate between cells
window_m: 6.4
