# Named task groups for multi-task training / evaluation: task=<group name>.
cliport-planar-seen:
  - put-blocks-in-bowls-seen-colors
  - stack-block-pyramid-seq-seen-colors
  - towers-of-hanoi-seq-seen-colors
  - packing-box-pairs-seen-colors
  - assembling-kits-seq-seen-colors
cliport-planar-unseen:
  - put-blocks-in-bowls-unseen-colors
  - stack-block-pyramid-seq-unseen-colors
  - towers-of-hanoi-seq-unseen-colors
  - packing-box-pairs-unseen-colors
  - assembling-kits-seq-unseen-colors
  - packing-shapes
sixdof:
  - pour-water-color-seen-colors
  - pour-water-size
  - pour-water-size-unseen-sizes
  - pour-water-relative
  - open-drawer
  - close-drawer
  - open-door
