# The paper's configuration (KITTI input): ResNet-50 + FPN, 1216x384, D = 112 depth bins
# 2.0-57.5 m (step 0.5), C_PV = 80, BEV 128x128 at 0.4 m (x in [0, 51.2), y in [-25.6, 25.6)),
# 8x8 keypoint blocks (256 keypoints), 248-d descriptors, tau 0.01, window half the extent.
# Every lever is off: no depth prior, linear bins, stride 16 lifting, plain sum pooling.
name: paper
backbone: resnet50
fpn_channels: 512
norm: batch
image_width: 1216
image_height: 384
lift_stride: 16
depth_min: 2.0
depth_max: 57.5
depth_bins: 112
depth_spacing: linear
c_pv: 80
z_min: -5.0
z_max: 3.0
bev_norm: none
depth_prior: none
x_min: 0.0
x_max: 51.2
y_min: -25.6
y_max: 25.6
cell: 0.4
unet_widths: [8, 16, 32, 64, 128]
desc_dim: 248
block: 8
tau: 0.01
window_m: 25.6
