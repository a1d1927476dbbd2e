"""Training: the scene a run reads, augmentations, targets, losses and one iteration."""
