# transporter_lang_cpu for 6-DoF mode: later keypoints move tens of centimetres from their
# predecessor (a drawer is pulled 14 cm, 25 cells of sixdof_cpu), and the transport can only place
# a keypoint relative to structure its query crop sees, so the crop is 64 cells (36 cm) instead of
# 32. That is affordable because the query network runs once on an unrotated crop and its kernels
# are rotated (query_rotation: features, from transporter_lang_cpu): a training step then costs no
# more than with a 32-cell crop rotated 12 times at the input (benchmarks/bench_train.py).
# z is regressed above the table, not as an offset from the heightmap at the cell: at a cabinet's
# front a cell's error moves the heightmap by the cabinet's height.
defaults:
  - transporter_lang_cpu
  - _self_
name: transporter_lang_cpu_sixdof
crop_size: 64
heads:
  z_from: table
