"""Episode files, demonstration generation, labels, dataset and augmentation."""
