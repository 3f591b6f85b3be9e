# Visual edges only, no robust kernel (the ablation that shows what outliers do).
window: 20
max_visual_edges: 3
smoother: incremental
visual:
  kernel: none
sensors:
  visual: true
  wheel: false
  gyro: false
