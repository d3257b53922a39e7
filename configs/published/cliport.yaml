# CLIPort's published scores (mean %, 100 evaluation episodes per cell) by demonstration count,
# as Shridhar et al. (2021), CLIPort, Appendix D gives them;
# the task names are this project's (CLIPort's packing-*-google-objects-* are packing-*-objects-*,
# packing-unseen-shapes is packing-shapes). scripts/report.py --published shows them beside ours.
# Their cells average 100 evaluation episodes, ours 50 test episodes. CLIPort's multi-task model was
# trained on its ten tasks, packing-unseen-shapes among them; here packing-shapes is in the unseen
# group (cliport-planar-unseen), held out of the multi-task model, so that column does not compare.
source: "Shridhar et al. (2021), CLIPort, Appendix D: single-task models trained 200k iterations at batch 1, the multi-task model 600k, on a GPU"
rows:
  CLIPort single-task:
    align-rope: {1: 20.1, 10: 77.4, 100: 85.6, 1000: 95.4}
    assembling-kits-seq-seen-colors: {1: 12.2, 10: 17.8, 100: 47, 1000: 66.6}
    assembling-kits-seq-unseen-colors: {1: 16.2, 10: 18, 100: 35.4, 1000: 34.8}
    packing-box-pairs-seen-colors: {1: 51.6, 10: 82.9, 100: 92.7, 1000: 98.2}
    packing-box-pairs-unseen-colors: {1: 45.6, 10: 65.3, 100: 68.6, 1000: 71.5}
    packing-seen-objects-group: {1: 52.7, 10: 67, 100: 84.1, 1000: 94}
    packing-seen-objects-seq: {1: 14.8, 10: 59.5, 100: 86.8, 1000: 96.2}
    packing-shapes: {1: 21, 10: 26, 100: 40, 1000: 37}
    packing-unseen-objects-group: {1: 61.5, 10: 66.2, 100: 78.4, 1000: 81.5}
    packing-unseen-objects-seq: {1: 27.2, 10: 50, 100: 65.5, 1000: 71.9}
    put-blocks-in-bowls-seen-colors: {1: 23.5, 10: 68.3, 100: 92.5, 1000: 100}
    put-blocks-in-bowls-unseen-colors: {1: 18, 10: 35.3, 100: 37.3, 1000: 25}
    separating-piles-seen-colors: {1: 54.5, 10: 59.5, 100: 93.1, 1000: 98}
    separating-piles-unseen-colors: {1: 47.2, 10: 51, 100: 76.6, 1000: 75.2}
    stack-block-pyramid-seq-seen-colors: {1: 28.3, 10: 64.7, 100: 93.3, 1000: 98.8}
    stack-block-pyramid-seq-unseen-colors: {1: 13.7, 10: 24.3, 100: 31.2, 1000: 41.3}
    towers-of-hanoi-seq-seen-colors: {1: 59.4, 10: 92.9, 100: 97.4, 1000: 100}
    towers-of-hanoi-seq-unseen-colors: {1: 56.1, 10: 89.7, 100: 95.9, 1000: 99.4}
  CLIPort multi-task:
    align-rope: {1: 19.6, 10: 49.3, 100: 82.4, 1000: 74.9}
    assembling-kits-seq-seen-colors: {1: 11.4, 10: 34.8, 100: 46.2, 1000: 52.4}
    assembling-kits-seq-unseen-colors: {1: 7.8, 10: 21.6, 100: 29, 1000: 25.4}
    packing-box-pairs-seen-colors: {1: 66.8, 10: 88.6, 100: 94.1, 1000: 96.6}
    packing-box-pairs-unseen-colors: {1: 59, 10: 69.7, 100: 76.2, 1000: 71.4}
    packing-seen-objects-group: {1: 71.3, 10: 84.6, 100: 89.6, 1000: 88.3}
    packing-seen-objects-seq: {1: 41.6, 10: 78.4, 100: 85, 1000: 84.4}
    packing-shapes: {1: 25, 10: 35, 100: 37, 1000: 31}
    packing-unseen-objects-group: {1: 68.4, 10: 69.6, 100: 78.4, 1000: 80.3}
    packing-unseen-objects-seq: {1: 40.7, 10: 51.1, 100: 65.8, 1000: 70.3}
    put-blocks-in-bowls-seen-colors: {1: 54, 10: 90.2, 100: 99.5, 1000: 100}
    put-blocks-in-bowls-unseen-colors: {1: 32, 10: 48.8, 100: 55.3, 1000: 45.8}
    separating-piles-seen-colors: {1: 48.9, 10: 72.4, 100: 90.3, 1000: 89}
    separating-piles-unseen-colors: {1: 56.6, 10: 62.6, 100: 64.9, 1000: 62.8}
    stack-block-pyramid-seq-seen-colors: {1: 33.5, 10: 75.3, 100: 96.8, 1000: 96.5}
    stack-block-pyramid-seq-unseen-colors: {1: 23.3, 10: 26.8, 100: 31.7, 1000: 22.2}
    towers-of-hanoi-seq-seen-colors: {1: 61.6, 10: 96.3, 100: 98.7, 1000: 98.1}
    towers-of-hanoi-seq-unseen-colors: {1: 60.1, 10: 65.6, 100: 76.7, 1000: 68.7}
